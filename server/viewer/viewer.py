"""The live browser viewer: viser servers showing the live session or a stored run.

Two viser servers on private loopback ports share one scene: the presenter's, with every
panel, and the audience's, with a watching panel only. The :class:`~server.viewer.gate.ViewerGate`
on the public port admits each browser by the access model and relays it to the server of its
role (see ``server.access``). The audience's server sends fewer and smaller updates
(``server.viewer.rates``) and hangs the class demo under ``/class``, which a student's own
swarm (``server.viewer.sandbox``, opened from the audience's panel) hides in that browser.

A frame loop in its own thread reads ``session.snapshot()`` (never blocking the simulation
thread), at most ``fps`` times a second sends one batched scene update inside
``server.atomic()``, and every ``SLOW_PERIOD`` refreshes plots, readouts and controls. Wakes are
resent at most every ``scene.TRAIL_WALL_PERIOD``. viser coalesces messages per client, so a slow
browser drops frames instead of delaying the others. The session's events (divergence, end of
run, refused commands) become notifications in every browser.

A single-drone mission is computed by a :class:`~server.viewer.mission.MissionRunner` thread;
the frame loop picks up the finished record and shows it as a replay (the live session keeps
running underneath), like a stored run.
"""

from __future__ import annotations

import collections
import contextlib
import io
import logging
import math
import secrets
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import ExitStack, contextmanager
from dataclasses import astuple, dataclass
from typing import Any, Literal

import viser

from server.access import AccessPolicy, Role, is_loopback
from server.links import display_host, join_link
from server.live import LiveSession
from server.run_names import run_name
from server.store import StoreError, StoreFull
from server.viewer.audience import WATCHING_LABEL, AudiencePanels
from server.viewer.classroom import ClassroomPanel
from server.viewer.gate import ViewerGate, admit_gate_only, refuse_share_url
from server.viewer.gui import Gui, build_gui
from server.viewer.mission import MissionReplay, MissionRunner
from server.viewer.mission_scene import MissionScene
from server.viewer.plots import MetricHistory, second_swarm_series
from server.viewer.rates import AUDIENCE, PRESENTER, Pace, StreamRates
from server.viewer.recording import export_mission, export_replay
from server.viewer.sandbox import Sandbox, SandboxLimits, SandboxManager, SandboxRefused
from server.viewer.sandbox_panel import SandboxPanel
from server.viewer.scene import DEFAULT_FAR, SceneOptions, SwarmScene, point_cameras
from server.viewer.source import (
    Frame,
    Replay,
    StoredRuns,
    Timeline,
    live_frame,
)
from sim.config import ConfigError
from sim.mission import MissionConfig

log = logging.getLogger(__name__)

SLOW_PERIOD = 0.25
"""Wall time between two refreshes of plots, readouts and synced controls [s]."""

CLASS_ROOT = "/class"
"""The audience's scene-tree node holding the class demo (a student's own swarm hides it)."""


@dataclass
class Stage:
    """One viser server with its copy of the swarm and mission scenes, and how much of them
    it streams (``rates``); ``drawn`` is what it sent last, ``pace`` times its updates."""

    server: viser.ViserServer
    scene: SwarmScene
    mission_scene: MissionScene
    rates: StreamRates
    pace: Pace
    drawn: tuple[object, ...] | None = None

    @classmethod
    def start(
        cls, label: str, gate_secret: str, rates: StreamRates = PRESENTER, root: str = ""
    ) -> Stage:
        """A viser server on a private loopback port that admits the gate's relay only and
        opens no share tunnel, its swarm scene under ``root``.

        viser's startup banner, which would advertise the private port, is kept off stdout.
        """
        with contextlib.redirect_stdout(io.StringIO()):
            server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        admit_gate_only(server, gate_secret)
        refuse_share_url(server)
        server.gui.set_panel_label(label)
        scene = SwarmScene(server, root=root, rates=rates)
        return cls(server, scene, MissionScene(server), rates, Pace(rates.scene_period))

    def due(self, drawn: tuple[object, ...], now: float) -> bool:
        """Whether to send ``drawn`` now: it is new and the stage's scene period passed."""
        if drawn == self.drawn or not self.pace.due(now):
            return False
        self.drawn = drawn
        return True


def status_text(
    status: Mapping[str, Any], sim_rate: float, plain: Callable[[str], str] = str
) -> str:
    """The Simulation folder's status in words: time, state and the simulated speed
    (``sim_rate``, simulated s per wall s, measured) while playing; a finished run says so and
    how to fly it again instead of a speed of 0."""
    state = "playing" if status["playing"] else "paused"
    if status["finished"]:
        state = "finished"
    drones = f"{status['nb_agents']} drones"
    if status.get("compare"):
        drones = f"two swarms of {drones}"
    lines = [
        f"**Time {status['time']:.1f} s** of {status['end_time']:g} s · step {status['step']}"
        f" · {drones} · {state}"
    ]
    if status["finished"]:
        lines.append("The run reached its end time: press **Reset** to fly it again.")
    elif status["playing"]:
        rate = f"{sim_rate:.2f}x" if math.isfinite(sim_rate) else "–"
        lines.append(
            f"Simulated speed: {rate} real time · computing takes "
            f"{status['rtf']:.3f} s per simulated second"
        )
    if status["error"]:
        lines.append(f"**Stopped:** {plain(status['error'])}")
    return "\n\n".join(lines)


class Viewer:
    """The 3D viewer and GUI of ``session`` on ``http://host:port``.

    Args:
        session: the live simulation to show and control.
        host, port: the public address (port 0: any free port; a busy port is an error).
        store: the run store for "open run" and "save live run" (optional).
        fps: largest scene update rate [Hz].
        policy: who may watch and who may control (default: open on loopback; an exposed
            ``host`` needs a policy with a token).
        sandbox_limits: the limits of the students' sandboxes (default: ``SandboxLimits()``).
    """

    def __init__(
        self,
        session: LiveSession,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        store: StoredRuns | None = None,
        fps: float = 30.0,
        policy: AccessPolicy | None = None,
        sandbox_limits: SandboxLimits | None = None,
    ) -> None:
        if policy is None:
            if not is_loopback(host):
                raise ValueError(f"host {host}: an exposed viewer needs an access policy")
            policy = AccessPolicy.open_local()
        self.policy = policy
        self.session = session
        self.store = store
        self.options = SceneOptions()
        self.replay: Replay | None = None
        self.mission: MissionReplay | None = None
        self.runner = MissionRunner()
        self.replay_time = 0.0
        self.replay_playing = True
        self.replay_rate = 1.0
        self._host, self._port, self._period = host, port, 1.0 / fps
        self._events: collections.deque[str] = collections.deque(maxlen=50)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._scene_key: tuple[str, int] | None = None
        self._last_slow = -math.inf
        self._last_tick = time.perf_counter()
        self._rate_probe: tuple[float, float] | None = None
        self._sim_rate = math.nan
        self.history = MetricHistory()
        self.sandboxes = SandboxManager(session, sandbox_limits)
        self.presenter: Stage
        self.audience: Stage
        self.server: viser.ViserServer
        self.scene: SwarmScene
        self.mission_scene: MissionScene
        self.gui: Gui
        self.audience_panels: AudiencePanels
        self.classroom: ClassroomPanel
        self.gate: ViewerGate

    # ---------------------------------------------------------------- lifecycle

    @property
    def url(self) -> str:
        """The address to open in a browser (the public port)."""
        host = "127.0.0.1" if self._host in ("0.0.0.0", "::", "") else self._host
        return f"http://{host}:{self.gate.port}"

    @property
    def stages(self) -> tuple[Stage, Stage]:
        """The presenter's and the audience's viser servers with their scenes."""
        return self.presenter, self.audience

    def start(self) -> None:
        """Start the viser servers and the gate, build the panels and start the frame loop."""
        secret = secrets.token_urlsafe(24)
        self.presenter = Stage.start("SwarmLab", secret)
        self.audience = Stage.start(WATCHING_LABEL, secret, AUDIENCE, CLASS_ROOT)
        self.server = self.presenter.server
        self.scene = self.presenter.scene
        self.mission_scene = self.presenter.mission_scene
        self.gate = ViewerGate(
            self.policy,
            host=self._host,
            port=self._port,
            upstream=self._upstream_port,
            secret=secret,
        )
        try:
            self.gate.start()
        except OSError:
            for stage in self.stages:
                stage.server.stop()
            raise
        self.gui = build_gui(self)
        base = f"http://{display_host(self._host)}:{self.gate.port}"
        self.classroom = ClassroomPanel(
            self.server.gui,
            join_link(base, self.policy),
            self._allow_sandboxes,
            self.sandboxes.limits.max_sandboxes,
        )
        self.audience_panels = AudiencePanels(self.audience.server, on_own_swarm=self.open_sandbox)
        self.audience.server.on_client_disconnect(
            lambda client: self.sandboxes.close(client.client_id, "left")
        )
        self.sandboxes.start()
        self.gui.controls.on_pending = self._show_pending
        self.session.on_event(self._events.append)
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="viewer-frames", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the frame loop, any mission being computed, a tuning of the panel's own and
        the viser server (the session keeps running). Once: later calls do nothing."""
        if self._stop.is_set():
            return
        self._stop.set()  # the frame loop ends after its current frame
        self.runner.stop()
        self.gui.tuning.close()
        self.sandboxes.stop()
        if self._thread is not None:
            self._thread.join(5.0)
        self.gate.stop()
        for stage in self.stages:
            stage.server.stop()

    def _upstream_port(self, role: Role) -> int:
        """The private port of the viser server that serves ``role``."""
        stage = self.presenter if role == "presenter" else self.audience
        return stage.server.get_port()

    @contextmanager
    def _atomic(self) -> Iterator[None]:
        """One scene update for both servers (each sends it in one websocket window)."""
        with ExitStack() as stack:
            for stage in self.stages:
                stack.enter_context(stage.server.atomic())
            yield

    # ---------------------------------------------------------------- actions

    def notify(
        self,
        client: viser.ClientHandle | None,
        message: str,
        *,
        title: str = "Refused",
        colour: str = "red",
    ) -> None:
        """Show ``message`` to ``client`` (None: to every browser)."""
        clients = [client] if client is not None else list(self.server.get_clients().values())
        for c in clients:
            c.add_notification(title, message, auto_close_seconds=8.0, color=colour)

    def _allow_sandboxes(self, allowed: bool) -> None:
        """The Class folder's switch: students may open a sandbox (off closes them all)."""
        self.sandboxes.set_enabled(allowed)
        self.audience_panels.allow_sandboxes(allowed)

    def open_sandbox(self, client: viser.ClientHandle) -> None:
        """Fork the class demo into a sandbox that only ``client`` (an audience browser) sees
        and controls; a refusal is shown to that browser."""
        stage = self.audience

        def view(box: Sandbox) -> SandboxPanel:
            return SandboxPanel(
                box, client, self.sandboxes, self.audience_panels, stage.scene.camera
            )

        try:
            self.sandboxes.open(client.client_id, view)
        except SandboxRefused as err:
            client.add_notification("No sandbox", str(err), auto_close_seconds=8.0, color="red")

    def apply_restart(self, client: viser.ClientHandle | None = None) -> None:
        """Restart the live run with the pending restart-only changes."""
        try:
            self.gui.controls.apply_restart()
        except ConfigError as err:
            self.notify(client, str(err))

    def select(self, index: int) -> None:
        """Highlight drone ``index`` and show its state plots."""
        self.options.selected = index
        self.gui.inspector.clear()

    def open_folder(self, folder: str, client: viser.ClientHandle | None = None) -> None:
        """Replay a ``swarmlab run --out`` folder."""
        try:
            self.open_replay(Replay.from_folder(folder))
        except ConfigError as err:
            self.notify(client, str(err), title="Cannot open the run")

    def open_run(self, run_id: str, client: viser.ClientHandle | None = None) -> None:
        """Replay run ``run_id`` of the store."""
        if self.store is None:
            return
        try:
            run_id = run_id.strip()
            record = self.store.load_record(run_id)
            self.open_replay(Replay(record, run_name(self.store.get(run_id) or {}, run_id)))
        except (KeyError, ConfigError) as err:
            self.notify(client, f"run {run_id!r}: {err}", title="Cannot open the run")

    def save_live_run(self, client: viser.ClientHandle | None = None) -> str | None:
        """Save the live run so far to the store; returns its run id."""
        if self.store is None:
            return None
        try:
            run_id = self.store.save_record(self.session.record())
        except StoreFull as err:
            self.notify(client, str(err), title="The run store is full")
            return None
        except StoreError as err:  # a full disk, a store that cannot be written
            self.notify(client, str(err), title="The run could not be saved")
            return None
        self.notify(client, f"Saved as run {run_id}.", title="Saved", colour="green")
        return run_id

    def open_replay(self, replay: Replay) -> None:
        """Show ``replay`` instead of the live session (or a mission), from its start."""
        self._close_mission()
        self.replay_time = float(replay.time[0])
        self.replay = replay
        scrubber = self.gui.scrubber
        scrubber.max = float(replay.time[-1])
        scrubber.min = float(replay.time[0])
        scrubber.step = float(replay.config.sim.sample_period)
        scrubber.disabled = False
        self.gui.replay_status.content = (
            f"Replaying **{replay.name}**: {replay.pos.shape[1]} agents, "
            f"{replay.time[-1]:.1f} s, {replay.n_frames} samples."
        )

    def close_replay(self) -> None:
        """Go back to the live session (from a stored run or a mission)."""
        self.replay = None
        self._close_mission()
        self.gui.scrubber.disabled = True
        self.gui.replay_status.content = "Showing the live simulation."

    def fly_mission(
        self, config: MissionConfig, name: str, client: viser.ClientHandle | None = None
    ) -> None:
        """Compute ``config`` in the background (cancelling any mission being computed); the
        frame loop shows it when done."""
        self.runner.start(config, name, client)
        self.gui.drone.cancel.disabled = False

    def cancel_mission(self) -> None:
        """Stop computing the requested mission."""
        self.runner.cancel()
        self.gui.drone.status.content = "Mission cancelled."

    def open_mission(self, mission: MissionReplay) -> None:
        """Show ``mission`` instead of the live session (or a stored run), from its start."""
        self.replay = None
        self.gui.scrubber.disabled = True
        self.gui.replay_status.content = f"Showing the mission {mission.name} (Drone tab)."
        self.replay_time = float(mission.time[0])
        self.mission = mission
        drone = self.gui.drone
        drone.scrubber.max = float(mission.time[-1])
        drone.scrubber.min = float(mission.time[0])
        drone.scrubber.step = float(mission.config.sim.sample_period)
        drone.scrubber.disabled = False
        for button in drone.exports:
            button.disabled = False
        drone.status.content = "Showing " + mission.summary()
        drone.plots.build(mission.drone, mission.time, mission.record.states)

    def _close_mission(self) -> None:
        if self.mission is not None:
            self.mission = None
            self.gui.drone.scrubber.disabled = True
            for button in self.gui.drone.exports:
                button.disabled = True
            self.gui.drone.status.content = "Showing the live swarm."

    def seek(self, t: float) -> None:
        """Move the replay to time ``t`` [s]."""
        self.replay_time = t

    def export(self, fmt: Literal["viser", "html"] = "viser") -> bytes:
        """What is shown, the mission, the replay or else the live run so far, as a ``.viser``
        recording or an HTML page."""
        mission = self.mission
        if mission is not None:
            return export_mission(mission, self.options, fmt=fmt)
        replay = self.replay or Replay(self.session.record(), "live run")
        return export_replay(replay, self.options, fmt=fmt)

    def download(self, client: viser.ClientHandle | None, fmt: Literal["viser", "html"]) -> None:
        """Send the export to ``client``'s browser as a file download."""
        shown = self.mission or self.replay
        name = (shown.name if shown is not None else "live-run").replace(" ", "-")
        try:
            data = self.export(fmt)
        except ConfigError as err:
            self.notify(client, str(err), title="Cannot export")
            return
        target = client if client is not None else self.server
        target.send_file_download(f"{name}.{'viser' if fmt == 'viser' else 'html'}", data)

    # ---------------------------------------------------------------- the frame loop

    def _loop(self) -> None:
        deadline = time.perf_counter()
        while not self._stop.is_set():
            try:
                self._tick(time.perf_counter())
            except Exception:  # a bad frame must not end the viewer
                log.exception("viewer frame failed")
            deadline = max(deadline + self._period, time.perf_counter() - self._period)
            self._stop.wait(max(0.0, deadline - time.perf_counter()))

    def _tick(self, now: float) -> None:
        elapsed, self._last_tick = now - self._last_tick, now
        while self._events:
            self._announce(self._events.popleft())
        self._collect_missions()
        if self.mission is not None:
            self._tick_mission(self.mission, elapsed, now)
        else:
            self._tick_swarm(elapsed, now)

    def _tick_swarm(self, elapsed: float, now: float) -> None:
        frame = self._replay_frame(elapsed) if self.replay else self._live_frame()
        if frame.scene_key != self._scene_key or len(frame.pos) != self.scene.n_agents:
            self._rebuild(frame)
        drawn = (frame.scene_key, frame.time, frame.config, astuple(self.options))
        for stage in self.stages:
            if stage.due(drawn, now):
                with stage.server.atomic():  # one websocket window
                    stage.scene.update(frame, self.options, now)
                    if self.options.follow:
                        stage.scene.follow(frame)
        if self.replay is None and 0 <= self.options.selected < len(frame.pos):
            i = self.options.selected
            self.gui.inspector.add(frame.time, frame.pos[i], frame.vel[i])
        if now - self._last_slow >= SLOW_PERIOD:
            self._last_slow = now
            self._refresh(frame, now)
            self._show_mission_progress()

    def _tick_mission(self, mission: MissionReplay, elapsed: float, now: float) -> None:
        k = mission.index_at(self._advance(mission, elapsed))
        if self._scene_key != mission.key:
            for stage in self.stages:
                stage.mission_scene.build(mission)
            self._scene_key = mission.key
            self._redraw()
        with self._atomic():
            for stage in self.stages:
                stage.mission_scene.update(mission, k, self.options, now)
                if self.options.follow:
                    stage.mission_scene.follow(mission, k)
        if now - self._last_slow >= SLOW_PERIOD:
            self._last_slow = now
            self.gui.drone.plots.show(k)
            self.gui.drone.scrubber.value = round(self.replay_time, 6)
            self._show_mission_progress()

    def _collect_missions(self) -> None:
        """Open the missions the runner finished; report the ones that failed."""
        while self.runner.outcomes:
            outcome = self.runner.outcomes.popleft()
            job = outcome.job
            if outcome.record is None:
                self.notify(job.client, str(outcome.error), title="Mission failed")
                self.gui.drone.status.content = f"**{job.name}** failed: {outcome.error}"
                continue
            try:
                self.open_mission(MissionReplay(outcome.record, job.name))
            except ConfigError as err:
                self.notify(job.client, str(err), title="Mission failed")

    def _show_mission_progress(self) -> None:
        drone = self.gui.drone
        progress = self.runner.progress()
        drone.cancel.disabled = progress is None
        drone.progress.visible = progress is not None
        if progress is None:
            return
        job, fraction = progress
        drone.progress.value = round(100.0 * fraction, 1)
        drone.status.content = (
            f"Computing **{job.name}**: {100 * fraction:.0f} % "
            f"({fraction * job.config.sim.end_time:.1f} of {job.config.sim.end_time:g} s)."
        )

    def _live_frame(self) -> Frame:
        state = self.session.state()  # snapshot and generation published together
        snapshot = state.snapshot
        frame = live_frame(snapshot, state.generation, state.second)
        if frame.scene_key == self._scene_key:
            metrics = snapshot.metrics
            if state.second is not None:
                metrics = {**metrics, **second_swarm_series(state.second.metrics)}
            self._history_add(frame, metrics)
        return frame

    def _history_add(self, frame: Frame, metrics: dict[str, float]) -> None:
        self.history.add(frame.time, metrics, frame.config.sim.sample_period)

    def _advance(self, timeline: Timeline, elapsed: float) -> float:
        """Move the replay time on by ``elapsed`` wall seconds (looping); returns it."""
        if self.replay_playing:
            self.replay_time += elapsed * self.replay_rate
            if self.replay_time > timeline.time[-1]:
                self.replay_time = float(timeline.time[0])
        return self.replay_time

    def _replay_frame(self, elapsed: float) -> Frame:
        replay = self.replay
        assert replay is not None
        return replay.frame(replay.index_at(self._advance(replay, elapsed)))

    def _rebuild(self, frame: Frame) -> None:
        after_mission = self._scene_key is not None and self._scene_key[0] == "mission"
        for stage in self.stages:
            stage.scene.build(frame)
            if after_mission:
                stage.server.initial_camera.far = DEFAULT_FAR
                point_cameras(stage.server)
        self._scene_key = frame.scene_key
        self._redraw()
        self.history.clear()
        self.gui.inspector.clear()
        self.gui.selected.max = len(frame.pos) - 1
        if self.options.selected >= len(frame.pos):
            self.gui.selected.value = 0

    def _redraw(self) -> None:
        """Send the next frame to every stage (a new scene was built)."""
        for stage in self.stages:
            stage.drawn = None
            stage.pace.reset()

    def _refresh(self, frame: Frame, now: float) -> None:
        i = self.options.selected
        if self.replay is not None:
            replay = self.replay
            k = replay.index_at(self.replay_time) + 1
            series = {name: values[:k] for name, values in replay.series.items()}
            self.gui.plots.update(replay.time[:k], series, replay.config)
            self.audience_panels.update(
                f"Replaying {replay.name}.", replay.time[:k], series, replay.config, now
            )
            if 0 <= i < replay.pos.shape[1]:
                self.gui.inspector.show_history(
                    replay.time[:k], replay.pos[:k, i], replay.vel[:k, i]
                )
            self.gui.scrubber.value = round(self.replay_time, 6)
            return
        t, series = self.history.arrays()
        self.gui.plots.update(t, series, frame.config)
        self.gui.inspector.update()
        self.gui.controls.sync(frame.config)
        self._show_status(now)
        self.classroom.update(
            len(self.server.get_clients()),
            len(self.audience.server.get_clients()),
            len(self.sandboxes.sandboxes()),
        )
        self.audience_panels.update(self.gui.status.content, t, series, frame.config, now)

    def _show_status(self, now: float) -> None:
        status = self.session.status()
        if self._rate_probe is None or now - self._rate_probe[0] >= 1.0:
            if self._rate_probe is not None:
                wall, sim_time = self._rate_probe
                self._sim_rate = (status["time"] - sim_time) / (now - wall)
            self._rate_probe = (now, status["time"])
        self.gui.status.content = status_text(status, self._sim_rate, self.gui.controls.plain)

    def _show_pending(self) -> None:
        self.gui.pending.content = self.gui.controls.pending_summary()

    def _announce(self, message: str) -> None:
        plain = self.gui.controls.plain
        if message.startswith("paused:"):
            reason = plain(message.removeprefix("paused:").strip())
            self.notify(None, reason, title="Simulation paused")
        elif message.startswith("finished:"):
            self.notify(None, "The run reached its end time.", title="Finished", colour="blue")
        elif message.startswith("command refused:"):
            self.notify(None, plain(message.removeprefix("command refused:").strip()))
