"""The Drone tab against a real viser server on a free port: fly a mission, see it, go back."""

import numpy as np
import pytest
import zstandard

from server.viewer import meshes
from server.viewer.frames import ned_quaternion_to_viewer, ned_to_viewer
from tests.helpers import wait_for


def choose(form, preset):
    """Pick mission ``preset`` in the Drone tab's dropdown (which shows presets by title)."""
    form.preset_box.value = form.presets.word(preset)
    assert form.preset == preset


def fly(view, preset, **changes):
    """Choose ``preset``, apply ``changes`` through the widgets, fly; the mission once its
    scene is built (the frame loop opens it, then builds it on the same tick)."""
    form = view.gui.drone.form
    choose(form, preset)
    for key, value in changes.items():
        form.controls[key].handle.value = value
    assert form.overrides == changes
    view.fly_mission(form.config, form.name)

    def shown():
        mission = view.mission
        return (
            mission is not None
            and mission.name == form.name
            and (view.mission_scene.shown_key == mission.key)
        )

    assert wait_for(shown, 30)
    return view.mission


def shows_sample(view, k):
    mission, drone = view.mission, view.mission_scene.drone
    pos = ned_to_viewer(mission.pos[k])
    wxyz = ned_quaternion_to_viewer(mission.attitude[k])
    return np.allclose(drone.position, pos, atol=1e-6) and np.allclose(drone.wxyz, wxyz, atol=1e-6)


def test_a_quadcopter_mission_flies_replays_and_plots(viewer):
    mission = fly(viewer, "mission_controller", **{"sim.end_time": 3.0})
    assert mission.drone == "quadcopter" and mission.time[-1] == pytest.approx(3.0)
    viewer.replay_playing = False
    viewer.seek(1.5)
    k = mission.index_at(1.5)
    assert wait_for(lambda: shows_sample(viewer, k))
    assert np.allclose(viewer.mission_scene.drone.vertices, meshes.quadcopter()[0])
    charts = viewer.gui.drone.plots.charts
    assert {"Position [m]", "Velocity [m/s]", "Attitude [deg]", "Actuators: motors [0, 1]"} <= set(
        charts
    )
    assert wait_for(lambda: len(charts["Position [m]"].data[0]) == k + 1)
    h = charts["Position [m]"].data[3]
    assert np.allclose(h, mission.record.states["h"][: k + 1])
    assert [s["label"] for s in charts["Velocity [m/s]"].series][4:] == [
        "north (commanded)",
        "east (commanded)",
        "up (commanded)",
    ]
    assert not viewer.gui.drone.scrubber.disabled
    assert wait_for(lambda: viewer.gui.drone.scrubber.value == pytest.approx(1.5))


def recorded_messages(recording: bytes) -> bytes:
    """The messages of a ``.viser`` recording: an 8-byte length, then zstd."""
    return zstandard.ZstdDecompressor().decompress(recording[8:], max_output_size=10**8)


def test_a_shown_mission_exports_as_a_recording_and_a_page(viewer):
    exports = viewer.gui.drone.exports
    assert all(button.disabled for button in exports)  # nothing to export before a flight
    mission = fly(viewer, "mission_controller", **{"sim.end_time": 2.0})
    assert not any(button.disabled for button in exports)
    messages = recorded_messages(viewer.export("viser"))
    assert messages.count(b"/mission/drone") > len(mission.time) // 2  # the drone moves
    assert b"/mission/trail" in messages
    assert b"<html" in viewer.export("html")[:2000].lower()
    viewer.close_replay()
    assert all(button.disabled for button in exports)


def test_a_fixed_wing_planner_draws_city_tree_and_path_then_back_to_the_swarm(viewer):
    mission = fly(viewer, "mission_planner", **{"sim.end_time": 3.0})
    assert mission.drone == "fixed_wing"
    scene = viewer.server.scene
    assert wait_for(lambda: scene.get_handle_by_name("/mission/tree") is not None)
    plan = mission.record.plans[0]
    assert scene.get_handle_by_name("/mission/tree").points.shape == plan.tree.shape
    waypoints = scene.get_handle_by_name("/mission/waypoints").batched_positions
    assert np.allclose(waypoints, ned_to_viewer(plan.waypoints[:, :3]), atol=1e-3)
    buildings = scene.get_handle_by_name("/mission/buildings").batched_positions
    assert len(buildings) == len(mission.record.buildings) > 0
    assert np.allclose(viewer.mission_scene.drone.vertices, meshes.fixed_wing()[0])
    assert wait_for(lambda: viewer.mission_scene.trail is not None)
    charts = viewer.gui.drone.plots.charts
    assert "Actuators: surfaces [deg]" in charts and "Actuators: motors [0, 1]" not in charts
    assert wait_for(lambda: len(charts["Air data: airspeed [m/s]"].data[0]) > 1)
    viewer.close_replay()
    assert wait_for(lambda: viewer.scene.drones is not None and viewer.scene.n_agents == 12)
    assert viewer.session.status()["time"] > 0  # the swarm ran underneath


def test_a_refused_control_value_names_the_field_and_keeps_the_old_value(viewer):
    form = viewer.gui.drone.form
    choose(form, "mission_manager")  # Dubins paths: fixed wing only
    drone = form.controls["mission.drone"].handle
    assert drone.options == ("Quadcopter", "Fixed wing")  # choices in words
    drone.value = "Quadcopter"
    assert "mission.path" in form.last_error
    assert drone.value == "Fixed wing" and form.config.mission.drone == "fixed_wing"
    duration = form.controls["sim.end_time"].handle
    duration.value = -5.0
    assert "sim.end_time" in form.last_error
    assert duration.value == 200.0 and form.overrides == {}
    form.controls["mission.path"].handle.value = "Lines with fillets"
    drone.value = "Quadcopter"
    assert form.config.mission.drone == "quadcopter"
    assert form.overrides == {"mission.path": "fillet", "mission.drone": "quadcopter"}


def test_a_new_request_cancels_the_running_one_and_progress_shows(viewer):
    form = viewer.gui.drone.form
    choose(form, "mission_manager")  # 200 s: about 10 s of computing
    viewer.fly_mission(form.config, "long")
    assert wait_for(
        lambda: viewer.gui.drone.progress.value > 0 and viewer.gui.drone.progress.visible
    )
    assert "Computing **long**" in viewer.gui.drone.status.content
    long_job, _ = viewer.runner.progress()
    form.controls["sim.end_time"].handle.value = 2.0
    viewer.fly_mission(form.config, "short")
    assert long_job.cancelled.is_set()
    assert wait_for(lambda: viewer.mission is not None)
    assert viewer.mission.name == "short"
    long_job.thread.join(5)
    assert not long_job.thread.is_alive()
    assert all(o.job is not long_job for o in viewer.runner.outcomes)
    assert wait_for(lambda: not viewer.gui.drone.progress.visible)


def test_a_mission_that_cannot_fly_is_reported(viewer):
    form = viewer.gui.drone.form
    choose(form, "mission_planner")
    form.controls["sim.end_time"].handle.value = 2.0
    config = form.config.model_copy(
        update={"mission": form.config.mission.model_copy(update={"rrt_max_iterations": 1})}
    )
    viewer.fly_mission(config, "no path")
    assert wait_for(lambda: "failed" in viewer.gui.drone.status.content)
    assert viewer.mission is None
