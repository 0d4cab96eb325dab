"""swarmlab tune --ray: an address where nothing listens fails at once, a lost head ends the
study with the command that resumes it, and (slow) on a two-node local cluster both nodes run
trials and the study equals a local one with the same sampler seed and batch size.

The nodes listen on 127.0.0.2 (head) and 127.0.0.3, so that Ray keeps every connection on the
loopback range; usage statistics are off; each node is one ``ray start --block`` process in
its own process group, stopped by signalling that group (never a machine-wide ``ray stop``).
"""

from __future__ import annotations

import contextlib
import csv
import os
import secrets
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from server.cli import main
from server.studies import cli as study_cli
from server.studies.executors import ClusterLost, make_executor
from server.studies.ray_backend import HeadWatch
from server.studies.spec import SpecError, TuneSpec, parse_spec
from server.studies.tune import run_tune
from tests.study_helpers import InlineExecutor, tune_data

needs_ray = pytest.mark.skipif(shutil.which("ray") is None, reason="needs Ray (the cluster extra)")

ROOT = Path(__file__).resolve().parents[1]
READY = "block forever"


def _free_port(host: str) -> int:
    with socket.socket() as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


def _wait_for(path: Path, text: str, process: subprocess.Popen, timeout: float = 120) -> None:
    end = time.monotonic() + timeout
    while text not in path.read_text(errors="replace"):
        assert process.poll() is None, path.read_text(errors="replace")[-2000:]
        assert time.monotonic() < end, f"{path.name}: no {text!r} after {timeout} s"
        time.sleep(0.2)


def _stop(process: subprocess.Popen) -> None:
    """SIGTERM to the node's process group, SIGKILL to what is left after a grace period."""
    try:
        os.killpg(process.pid, signal.SIGTERM)
        process.wait(timeout=30)
    except subprocess.TimeoutExpired:
        pass
    except ProcessLookupError:
        return
    with contextlib.suppress(ProcessLookupError):
        os.killpg(process.pid, signal.SIGKILL)
    process.wait(timeout=30)


@pytest.fixture
def cluster(monkeypatch) -> Iterator[str]:
    """A head on 127.0.0.2 and a second node on 127.0.0.3, one CPU each; the head's address."""
    folder = Path(tempfile.mkdtemp(prefix="slray-", dir="/tmp"))  # short: Ray's socket paths
    token = folder / "token"
    token.write_text(secrets.token_hex(32))
    env = {
        **os.environ,
        "RAY_USAGE_STATS_ENABLED": "0",
        "RAY_AUTH_TOKEN_PATH": str(token),
        "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
    }
    for key in ("RAY_USAGE_STATS_ENABLED", "RAY_AUTH_TOKEN_PATH"):
        monkeypatch.setenv(key, env[key])
    port = _free_port("127.0.0.2")
    common = ["--num-cpus=1", "--disable-usage-stats", "--block"]
    nodes = []
    try:
        for name, args in (
            (
                "head",
                [
                    "--head",
                    "--node-ip-address=127.0.0.2",
                    f"--port={port}",
                    "--include-dashboard=false",
                    f"--temp-dir={folder}",
                ],
            ),
            ("node", [f"--address=127.0.0.2:{port}", "--node-ip-address=127.0.0.3"]),
        ):
            log = folder / f"{name}.log"
            with log.open("w") as out:
                process = subprocess.Popen(
                    ["ray", "start", *args, *common],
                    env=env,
                    stdout=out,
                    stderr=subprocess.STDOUT,
                    start_new_session=True,  # its own process group, stopped as one
                )
            nodes.append(process)
            _wait_for(log, READY, process)
        yield f"127.0.0.2:{port}"
    finally:
        for process in reversed(nodes):
            _stop(process)
        shutil.rmtree(folder, ignore_errors=True)


def _rows(out: Path) -> list[dict[str, str]]:
    with (out / "trials.csv").open(encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


@pytest.mark.slow
@needs_ray
def test_a_two_node_cluster_runs_the_trials_of_a_local_study(cluster, tmp_path):
    import ray

    from server.studies.ray_backend import RayExecutor

    spec = parse_spec(tune_data(trials=6, batch=3), kind="tune")
    assert isinstance(spec, TuneSpec)
    executor = RayExecutor(cluster)
    try:
        end = time.monotonic() + 60
        while sum(node["Alive"] for node in ray.nodes()) < 2:
            assert time.monotonic() < end, ray.nodes()
            time.sleep(0.2)
        assert executor.workers == 2
        run_tune(spec, tmp_path / "ray", executor)
    finally:
        executor.close()
    run_tune(spec, tmp_path / "local", InlineExecutor())
    on_ray, local = _rows(tmp_path / "ray"), _rows(tmp_path / "local")
    keys = ["trial", "fitness", *spec.params]
    assert [[r[k] for k in keys] for r in on_ray] == [[r[k] for k in keys] for r in local]
    hosts = {where.split(":")[0] for r in on_ray for where in r["where"].split()}
    assert hosts == {"127.0.0.2", "127.0.0.3"}


def _closed_port() -> int:
    """A loopback port where nothing listens (bound, then released)."""
    return _free_port("127.0.0.1")


def test_an_address_where_nothing_listens_fails_at_once_naming_it(tmp_path, capsys):
    address = f"127.0.0.1:{_closed_port()}"
    with pytest.raises(SpecError, match=f"--ray {address}: nothing answers"):
        make_executor(ray=address)
    spec_file = tmp_path / "tune.toml"
    spec_file.write_text(TUNE_TOML)
    assert main(["tune", str(spec_file), "--out", str(tmp_path / "o"), "--ray", address]) == 2
    assert f"--ray {address}: nothing answers" in capsys.readouterr().err
    with pytest.raises(SpecError, match="HOST:PORT"):
        make_executor(ray="127.0.0.1")


def test_the_head_watch_gives_up_after_its_grace_period():
    now = [0.0]
    answers = {0: None, 1: "refused", 5: "refused", 11: "refused", 12: None, 13: "refused"}
    answers.update({22: "refused", 23: "refused"})
    watch = HeadWatch(
        "127.0.0.2:1", grace=10, probe=lambda _: answers[now[0]], clock=lambda: now[0]
    )

    def check_at(t: int) -> None:
        now[0] = t
        watch.check()

    for t in (0, 1, 5):  # answers, then silent from t = 1
        check_at(t)
    with pytest.raises(ClusterLost, match=r"127\.0\.0\.2:1 has not answered for 10 s"):
        check_at(11)
    for t in (12, 13, 22):  # answers again at 12: the silence counts from 13
        check_at(t)
    with pytest.raises(ClusterLost):
        check_at(23)


TUNE_TOML = """
base = "paper_vasarhelyi"
overrides = { "sim.end_time" = 2, "swarm.nb_agents" = 5 }
seeds = [1]
trials = 4
batch = 2
[params]
"swarm.d_ref" = [8.0, 40.0]
"""


class LosesItsCluster(InlineExecutor):
    """Runs in this process, and loses its cluster after ``lost_after`` runs."""

    def __init__(self, lost_after: int) -> None:
        super().__init__()
        self.lost_after = lost_after

    def run(self, configs):
        for index, result in super().run(configs):
            if self.runs > self.lost_after:
                raise ClusterLost("the Ray head at 127.0.0.2:6379 has not answered for 10 s")
            yield index, result


def test_a_lost_cluster_ends_the_study_with_the_command_that_resumes_it(
    tmp_path, capsys, monkeypatch
):
    spec_file = tmp_path / "tune.toml"
    spec_file.write_text(TUNE_TOML)
    out = tmp_path / "study"
    monkeypatch.setattr(study_cli, "_executor", lambda *_: LosesItsCluster(lost_after=2))
    argv = ["tune", str(spec_file), "--out", str(out), "--ray", "127.0.0.2:6379", "--quiet"]
    assert main(argv) == study_cli.CLUSTER_LOST
    err = capsys.readouterr().err
    assert "127.0.0.2:6379 has not answered" in err
    command = f"swarmlab tune {spec_file} --out {out} --ray 127.0.0.2:6379 --quiet"
    assert f"resume it with:\n  {command}\n" in err
    monkeypatch.setattr(study_cli, "_executor", lambda *_: InlineExecutor())
    assert main(command.split()[1:]) == 0
    assert [r["trial"] for r in _rows(out)] == ["0", "1", "2", "3"]
