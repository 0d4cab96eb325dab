"""The GUI panels: Simulation, Lessons and Tune the swarm on top, then tabs Swarm, Algorithm,
View, Plots, Replay, Drone.

Panels follow SwarmLab's GUIs (spec §18): the swarm GUI's controls (Swarm tab), every gain of
both algorithms (Algorithm tab), and the drone GUI (Drone tab: fly a single-drone mission and
replay it with its state plots). One player shows replays: the Replay and Drone tabs' playing
and speed controls mirror each other. These are the presenter's panels: every presenter browser
sees and edits the same controls; the audience's browsers get panels of their own
(``server.viewer.audience``) with no control of the demo.

Everything shown is plain words for a class (labels are the fields' titles, see
``server.viewer.controls``), grouped by idea: the Swarm tab's folders (``SWARM_GROUPS``) and,
per algorithm, Flocking, Obstacles and a collapsed Advanced (``ALGORITHM_GROUPS``); SwarmLab's
quirks sit in the Algorithm tab's collapsed "Advanced: SwarmLab's quirks" folder.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from server.viewer.colours import COLOUR_MODES
from server.viewer.controls import ControlSet, field_label
from server.viewer.host import GuiHost
from server.viewer.lessons import LessonPicker
from server.viewer.mission import MissionForm
from server.viewer.plots import DroneInspector, MissionPlots, Plots
from server.viewer.presentation import PresentationMode
from server.viewer.tuning_panel import TuningPanel
from server.viewer.video import VideoRecorder
from sim.algorithms.olfati_saber import OlfatiSaberParams
from sim.algorithms.vasarhelyi import VasarhelyiParams
from sim.config import MapParams, QuirkParams, SimParams, SwarmParams
from sim.realism import RealismParams

SPEEDS: dict[str, float] = {
    "0.1x": 0.1,
    "0.25x": 0.25,
    "0.5x": 0.5,
    "1x (real time)": 1.0,
    "2x": 2.0,
    "5x": 5.0,
    "10x": 10.0,
    "100x": 100.0,
    "as fast as possible": math.inf,
}

ORIENTATION = "orientation"
"""Stands in a group for the migration-direction knob (``swarm.u_ref``)."""

SWARM_GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("Drones", ("swarm.nb_agents", "swarm.dynamics", "swarm.algorithm", "swarm.r_coll")),
    ("Navigation", ("swarm.mode", ORIENTATION, "swarm.v_ref")),
    ("Flocking", ("swarm.d_ref", "swarm.r", "swarm.max_neig")),
    ("Speed limits", ("swarm.max_v", "swarm.max_a")),
    ("Noise", ("swarm.c_r",)),
    (
        "Realism",
        (
            "realism.delay",
            "realism.gps_sigma",
            "realism.gps_tau",
            "realism.refresh_period",
            "realism.packet_loss",
            "realism.comm_range",
            "realism.inertia_tau",
        ),
    ),
    (
        "Obstacles ⟳",
        (
            "map.enabled",
            "map.generator",
            "map.density",
            "map.radius_min",
            "map.radius_max",
            "map.spheres_enabled",
            "map.arena_enabled",
        ),
    ),
    ("Run ⟳", ("sim.end_time", "sim.seed")),
)
"""The Swarm tab: folders of config keys, in order."""

SECTIONS: dict[str, type[Any]] = {
    "swarm": SwarmParams,
    "map": MapParams,
    "sim": SimParams,
    "realism": RealismParams,
}

ALGORITHM_GROUPS: dict[str, tuple[tuple[str, tuple[str, ...]], ...]] = {
    "vasarhelyi": (
        ("Flocking", ("r0_rep", "p_rep", "r0_fric", "c_fric", "v_fric")),
        ("Obstacles", ("r0_shill", "v_shill")),
        ("Advanced", ("p_fric", "a_fric", "p_shill", "a_shill")),
    ),
    "olfati_saber": (
        ("Flocking", ("c_vm", "a", "b")),
        ("Obstacles", ("r0", "c_pm_obs", "c_vm_obs")),
        ("Advanced", ("delta", "k", "lambda_")),
    ),
}
"""Each algorithm's gains by idea; a field not listed goes to its Advanced folder."""

REPLAY_RATES = ("0.5x", "1x", "2x", "5x", "10x", "20x")


@dataclass
class DroneTab:
    """The Drone tab's handles: the mission form, its run and its replay."""

    form: MissionForm
    fly: viser.GuiButtonHandle
    cancel: viser.GuiButtonHandle
    progress: viser.GuiProgressBarHandle
    status: viser.GuiMarkdownHandle
    scrubber: viser.GuiSliderHandle[float]
    plots: MissionPlots
    exports: tuple[viser.GuiButtonHandle, ...]


@dataclass
class Gui:
    """The handles the viewer updates."""

    controls: ControlSet
    status: viser.GuiMarkdownHandle
    pending: viser.GuiMarkdownHandle
    play: viser.GuiButtonHandle
    pause: viser.GuiButtonHandle
    speed: viser.GuiDropdownHandle[str]
    selected: viser.GuiNumberHandle[int]
    plots: Plots
    inspector: DroneInspector
    replay_status: viser.GuiMarkdownHandle
    scrubber: viser.GuiSliderHandle[float]
    replay_play: viser.GuiCheckboxHandle
    drone: DroneTab
    tuning: TuningPanel
    video: VideoRecorder


def orientation_to_u_ref(degrees: float) -> tuple[float, float, float]:
    """SwarmLab's orientation knob (180 = north): u_ref = (-cos o, -sin o, 0), NED."""
    o = math.radians(degrees)
    return (-math.cos(o), -math.sin(o), 0.0)


def u_ref_to_orientation(u_ref: Any) -> float:
    """The knob angle [deg] of a NED migration direction (its horizontal part)."""
    return float(np.degrees(np.arctan2(-u_ref[1], -u_ref[0])) % 360.0)


def build_gui(viewer: GuiHost) -> Gui:
    """Add every panel to ``viewer.server`` and wire it to ``viewer``."""
    server = viewer.server
    gui = server.gui
    gui.configure_theme(
        titlebar_content=None,
        control_width="medium",
        show_share_button=False,
    )
    controls = ControlSet(gui, viewer.session, viewer.notify)
    with gui.add_folder("Simulation"):
        play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
        pause = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE)
        step = gui.add_button(
            "Step", icon=viser.Icon.PLAYER_TRACK_NEXT, hint="One time step of the simulation"
        )
        reset = gui.add_button("Reset", icon=viser.Icon.REFRESH, hint="Start over from t = 0")
        speed = gui.add_dropdown("Speed", list(SPEEDS), initial_value=_speed_label(viewer))
        status = gui.add_markdown("")
        PresentationMode(server, gui)
    play.on_click(lambda _: viewer.session.play())
    pause.on_click(lambda _: viewer.session.pause())
    step.on_click(lambda _: viewer.session.step(1))
    reset.on_click(lambda _: viewer.session.reset())
    speed.on_update(lambda _: viewer.session.set_speed(SPEEDS[speed.value]))
    with gui.add_folder("Lessons", expand_by_default=False):
        LessonPicker(gui, viewer.session, viewer.notify)
    with gui.add_folder("Tune the swarm", expand_by_default=False):
        tuning = TuningPanel(gui, viewer.session, viewer.notify, store=viewer.store)

    tabs = gui.add_tab_group()
    with tabs.add_tab("Swarm", viser.Icon.USERS):
        gui.add_markdown("⟳ marks a setting applied by **Apply and restart**.")
        for folder, keys in SWARM_GROUPS:
            with gui.add_folder(folder):
                for key in keys:
                    if key == ORIENTATION:
                        _add_orientation(viewer, controls)
                        continue
                    section, name = key.split(".")
                    controls.add_field(key, SECTIONS[section], name)
        pending = gui.add_markdown("")
        restart = gui.add_button("Apply and restart", icon=viser.Icon.PLAYER_SKIP_FORWARD)
    restart.on_click(lambda event: viewer.apply_restart(event.client))

    with tabs.add_tab("Algorithm", viser.Icon.ADJUSTMENTS):
        gui.add_markdown("Changes apply at once to the running simulation.")
        for section, title, model in (
            ("vasarhelyi", "Vasarhelyi", VasarhelyiParams),
            ("olfati_saber", "Olfati-Saber", OlfatiSaberParams),
        ):
            with gui.add_folder(title):
                _add_groups(controls, section, model, ALGORITHM_GROUPS[section])
        with gui.add_folder("Advanced: SwarmLab's quirks", expand_by_default=False):
            gui.add_markdown(
                "How SwarmLab's known quirks are treated. The defaults reproduce the paper."
            )
            controls.add_model("quirks", QuirkParams)

    selected = _add_view_tab(tabs, viewer)
    with tabs.add_tab("Plots", viser.Icon.CHART_LINE):
        plots = Plots(gui)
        inspector = DroneInspector(gui)
    replay_status, scrubber, replay_play, rate, video = _add_replay_tab(tabs, viewer)
    drone = _add_drone_tab(tabs, viewer, replay_play, rate)
    return Gui(
        controls,
        status,
        pending,
        play,
        pause,
        speed,
        selected,
        plots,
        inspector,
        replay_status,
        scrubber,
        replay_play,
        drone,
        tuning,
        video,
    )


def _add_orientation(viewer: GuiHost, controls: ControlSet) -> None:
    """SwarmLab's migration-direction knob, shown as an angle, editing ``swarm.u_ref``."""
    knob = viewer.server.gui.add_slider(
        field_label(SwarmParams, "u_ref") + " [deg]",
        min=0.0,
        max=360.0,
        step=1.0,
        initial_value=u_ref_to_orientation(viewer.session.config.swarm.u_ref),
        marks=((0, "S"), (90, "W"), (180, "N"), (270, "E"), (360, "S")),
        hint="SwarmLab's knob: 180 = north, 270 = east",
    )
    controls.add_derived(
        "swarm.u_ref",
        knob,
        orientation_to_u_ref,
        u_ref_to_orientation,
        live=True,
        title="Migration direction",
        describe=lambda u: f"{u_ref_to_orientation(u):.0f} deg",
    )


def _add_groups(
    controls: ControlSet,
    section: str,
    model: type[Any],
    groups: tuple[tuple[str, tuple[str, ...]], ...],
) -> None:
    """Folders of ``model``'s fields; the fields no group names go to Advanced (collapsed)."""
    placed = {name for _, names in groups for name in names}
    rest = tuple(name for name in model.model_fields if name not in placed)
    for folder, names in groups:
        if folder == "Advanced":
            names = names + rest
        with controls.gui.add_folder(folder, expand_by_default=folder != "Advanced"):
            controls.add_model(section, model, only=names)
    if rest and all(folder != "Advanced" for folder, _ in groups):
        with controls.gui.add_folder("Advanced", expand_by_default=False):
            controls.add_model(section, model, only=rest)


def _speed_label(viewer: GuiHost) -> str:
    value = viewer.session.status()["speed"]
    return next((k for k, v in SPEEDS.items() if v == value), "1x (real time)")


def _add_view_tab(tabs: viser.GuiTabGroupHandle, viewer: GuiHost) -> viser.GuiNumberHandle[int]:
    gui = viewer.server.gui
    opts = viewer.options
    with tabs.add_tab("View", viser.Icon.EYE):
        mode = gui.add_dropdown("Colours", list(COLOUR_MODES), initial_value=opts.colour_mode)
        red = gui.add_checkbox("Collisions in red", opts.collisions_red)
        trails = gui.add_checkbox("Trails", opts.trails)
        length = gui.add_slider(
            "Trail length [s]", min=1.0, max=60.0, step=1.0, initial_value=opts.trail_length
        )
        links = gui.add_checkbox("Neighbour links", opts.links)
        migration = gui.add_checkbox("Migration arrow", opts.migration)
        follow = gui.add_checkbox("Follow the swarm", opts.follow)
        size = gui.add_slider(
            "Drone size [m]",
            min=0.2,
            max=10.0,
            step=0.1,
            initial_value=opts.marker_size,
            hint="Drawn size; drones are oversized to be seen, as in SwarmLab",
        )
        selected = gui.add_number(
            "Selected drone",
            0,
            min=0,
            step=1,
            hint="Highlighted in the scene; its state is in the Plots tab",
        )
    bindings: list[tuple[Any, str]] = [
        (mode, "colour_mode"),
        (red, "collisions_red"),
        (trails, "trails"),
        (length, "trail_length"),
        (links, "links"),
        (migration, "migration"),
        (follow, "follow"),
        (size, "marker_size"),
    ]
    for handle, attr in bindings:
        handle.on_update(lambda _, h=handle, a=attr: setattr(opts, a, h.value))
    selected.on_update(lambda _: viewer.select(int(selected.value)))
    return selected


def _add_replay_tab(
    tabs: viser.GuiTabGroupHandle, viewer: GuiHost
) -> tuple[
    viser.GuiMarkdownHandle,
    viser.GuiSliderHandle[float],
    viser.GuiCheckboxHandle,
    viser.GuiDropdownHandle[str],
    VideoRecorder,
]:
    gui = viewer.server.gui
    has_store = viewer.store is not None
    with tabs.add_tab("Replay", viser.Icon.PLAYER_PLAY):
        status = gui.add_markdown("Showing the live simulation.")
        folder = gui.add_text("Run folder", "", hint="A `swarmlab run --out` folder")
        open_folder = gui.add_button("Open folder")
        run_id = gui.add_text("Run id", "", disabled=not has_store, hint="A run of the run store")
        open_run = gui.add_button("Open run", disabled=not has_store)
        save = gui.add_button("Save live run to the store", disabled=not has_store)
        if not has_store:
            gui.add_markdown("*No run store is attached to this viewer.*")
        scrubber = gui.add_slider(
            "Replay time [s]", min=0.0, max=1.0, step=0.1, initial_value=0.0, disabled=True
        )
        playing = gui.add_checkbox("Replay playing", True)
        rate = gui.add_dropdown("Replay speed", REPLAY_RATES, initial_value="1x")
        live = gui.add_button("Back to live")
        export_viser = gui.add_button(
            "Export .viser recording", hint="What is shown: a mission, a replay, the live run"
        )
        export_html = gui.add_button("Export standalone HTML")
        video = VideoRecorder(viewer.server, gui)
    open_folder.on_click(lambda e: viewer.open_folder(folder.value, e.client))
    open_run.on_click(lambda e: viewer.open_run(run_id.value, e.client))
    save.on_click(lambda e: viewer.save_live_run(e.client))
    scrubber.on_update(lambda _: viewer.seek(float(scrubber.value)))
    live.on_click(lambda _: viewer.close_replay())
    export_viser.on_click(lambda e: viewer.download(e.client, "viser"))
    export_html.on_click(lambda e: viewer.download(e.client, "html"))
    return status, scrubber, playing, rate, video


def _add_drone_tab(
    tabs: viser.GuiTabGroupHandle,
    viewer: GuiHost,
    replay_play: viser.GuiCheckboxHandle,
    replay_rate: viser.GuiDropdownHandle[str],
) -> DroneTab:
    gui = viewer.server.gui
    with tabs.add_tab("Drone", viser.Icon.DRONE):
        gui.add_markdown(
            "SwarmLab's single-drone window: pick a mission, change it, fly it. "
            "The live swarm keeps running; **Back to the live swarm** shows it again."
        )
        form = MissionForm(gui, viewer.notify)
        fly = gui.add_button("Fly mission", icon=viser.Icon.PLANE_DEPARTURE)
        cancel = gui.add_button("Cancel", icon=viser.Icon.X, disabled=True)
        progress = gui.add_progress_bar(0.0, visible=False, animated=True)
        status = gui.add_markdown("No mission flown yet.")
        scrubber = gui.add_slider(
            "Mission time [s]", min=0.0, max=1.0, step=0.1, initial_value=0.0, disabled=True
        )
        playing = gui.add_checkbox("Mission playing", True)
        rate = gui.add_dropdown("Mission speed", REPLAY_RATES, initial_value="1x")
        live = gui.add_button("Back to the live swarm")
        export_viser = gui.add_button(
            "Export mission .viser", disabled=True, hint="The mission shown"
        )
        export_html = gui.add_button("Export mission HTML", disabled=True)
        folder = gui.add_folder("Drone state")
    plots = MissionPlots(gui, folder)
    export_viser.on_click(lambda e: viewer.download(e.client, "viser"))
    export_html.on_click(lambda e: viewer.download(e.client, "html"))
    fly.on_click(lambda e: viewer.fly_mission(form.config, form.name, e.client))
    cancel.on_click(lambda _: viewer.cancel_mission())
    scrubber.on_update(lambda _: viewer.seek(float(scrubber.value)))
    live.on_click(lambda _: viewer.close_replay())
    _mirror((replay_play, playing), lambda v: setattr(viewer, "replay_playing", v))
    _mirror((replay_rate, rate), lambda v: setattr(viewer, "replay_rate", float(v[:-1])))
    return DroneTab(
        form, fly, cancel, progress, status, scrubber, plots, (export_viser, export_html)
    )


def _mirror(handles: tuple[viser.GuiInputHandle[Any], ...], apply: Callable[[Any], None]) -> None:
    """Controls of one setting in two tabs: a change applies and shows in the others."""

    def changed(event: viser.GuiEvent[Any]) -> None:
        value = event.target.value
        apply(value)
        for handle in handles:
            if handle is not event.target and handle.value != value:
                handle.value = value

    for handle in handles:
        handle.on_update(changed)
