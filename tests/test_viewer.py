"""The viewer against a real viser server on a free port (no browser)."""

import math
import sqlite3
from pathlib import Path

import numpy as np

from server.export import write_run_folder
from server.viewer import Replay
from server.viewer.frames import ned_to_viewer
from sim.algorithms.olfati_saber import OlfatiSaberParams
from sim.algorithms.vasarhelyi import VasarhelyiParams
from sim.config import load_config
from sim.simulation import run_config
from tests.helpers import wait_for


def drawn_agents(view):
    drones = view.scene.drones
    return None if drones is None else drones.batched_positions.shape[0]


def test_panels_hold_every_algorithm_parameter(viewer):
    keys = set(viewer.gui.controls.controls)
    for section, model in (("vasarhelyi", VasarhelyiParams), ("olfati_saber", OlfatiSaberParams)):
        assert {f"{section}.{name}" for name in model.model_fields} <= keys
    assert {
        "swarm.nb_agents",
        "swarm.d_ref",
        "swarm.v_ref",
        "swarm.u_ref",
        "map.enabled",
        "sim.seed",
        "sim.end_time",
    } <= keys
    assert not viewer.gui.controls.controls["swarm.nb_agents"].live
    assert viewer.url.startswith("http://127.0.0.1:")
    assert wait_for(lambda: drawn_agents(viewer) == 12)


def test_a_control_changes_the_engine(viewer):
    viewer.gui.controls.controls["swarm.v_ref"].handles[0].value = 3.5
    assert wait_for(lambda: viewer.session.snapshot().config.swarm.v_ref == 3.5)
    knob = viewer.gui.controls.controls["swarm.u_ref"].handles[0]
    knob.value = 270.0  # SwarmLab's knob: east
    assert wait_for(lambda: np.allclose(viewer.session.snapshot().config.swarm.u_ref, (0, 1, 0)))


def test_an_out_of_range_value_is_refused_and_restored(viewer):
    control = viewer.gui.controls.controls["vasarhelyi.p_fric"]  # gt=0, no upper bound
    before = viewer.session.config.vasarhelyi.p_fric
    control.handles[0].value = -2.0
    assert "p_fric" in viewer.gui.controls.last_error
    assert control.handles[0].value == before
    assert viewer.session.config.vasarhelyi.p_fric == before


def test_apply_and_restart_rebuilds_the_scene_with_the_new_n(viewer):
    assert wait_for(lambda: drawn_agents(viewer) == 12)
    viewer.gui.controls.controls["swarm.nb_agents"].handles[0].value = 17
    assert viewer.gui.controls.pending == {"swarm.nb_agents": 17}
    assert viewer.session.config.swarm.nb_agents == 12  # not before the restart
    viewer.apply_restart()
    assert wait_for(lambda: drawn_agents(viewer) == 17)
    assert viewer.gui.controls.pending == {}


def test_a_stored_run_folder_replays_and_exports(viewer, tmp_path):
    record = run_config(
        load_config(None, {"swarm.nb_agents": 6, "map.enabled": False, "sim.end_time": 2})
    )
    write_run_folder(record, tmp_path)
    viewer.open_folder(str(tmp_path))
    assert isinstance(viewer.replay, Replay)
    viewer.replay_playing = False
    viewer.seek(1.0)
    k = viewer.replay.index_at(1.0)
    expected = ned_to_viewer(record.pos[k]).astype(np.float32)
    assert wait_for(
        lambda: (
            drawn_agents(viewer) == 6
            and np.allclose(viewer.scene.drones.batched_positions, expected, atol=1e-4)
        )
    )
    recording = viewer.export("viser")
    assert len(recording) > 1000
    assert b"<html" in viewer.export("html")[:2000].lower()
    viewer.close_replay()
    assert wait_for(lambda: drawn_agents(viewer) == 12)


def test_replay_of_a_record_without_trajectory_is_refused(viewer, tmp_path):
    record = run_config(
        load_config(None, {"map.enabled": False, "sim.end_time": 1, "sim.record_trajectory": False})
    )
    write_run_folder(record, tmp_path)
    viewer.open_folder(str(tmp_path))
    assert viewer.replay is None


def test_speed_dropdown_reaches_the_session(viewer):
    viewer.gui.speed.value = "as fast as possible"
    assert wait_for(lambda: viewer.session.status()["speed"] == math.inf)


def test_save_on_a_store_that_cannot_be_written_says_so(viewer):
    """A full disk or an unwritable store is told to the presenter, not raised into viser."""
    from server.store import StoreWriteError

    full = StoreWriteError(Path("/x.sqlite3"), "saving", sqlite3.OperationalError("disk I/O"))

    class Unwritable:
        def save_record(self, record):
            raise full

    shown = []
    viewer.store = Unwritable()
    viewer.notify = lambda client, message, **kw: shown.append((kw.get("title"), message))
    assert viewer.save_live_run() is None
    assert shown == [("The run could not be saved", str(full))]
