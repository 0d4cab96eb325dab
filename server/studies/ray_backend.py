"""Runs of a study as Ray tasks on an existing cluster (``swarmlab tune --ray ADDRESS``).

Needs the ``cluster`` extra (``pip install 'swarmlab-py[cluster]'``) here and on every node,
with the same version of this package. Each run is one task of one CPU that runs its
simulation on one kernel thread; a task lost with its node is retried elsewhere (Ray's
``max_retries``), so a study survives a node going away. The compiled kernels are cached per
node by numba (``cache=True``, beside the installed package): the first tasks on a node
compile them, the later ones load them. Results do not depend on where a run executed, so a
study on a cluster gives the trials of a local study with the same sampler seed and batch.

``address`` is ``auto`` (the cluster this machine belongs to) or ``HOST:PORT`` of the head.
When HOST is on the loopback range (a cluster of local nodes, as the tests start), the
driver joins with that address as its own node address, so that Ray never falls back to the
machine's network address. Usage statistics are switched off.

Before joining, ``HOST:PORT`` is probed over TCP (:data:`CONNECT_TIMEOUT`): with nothing
listening the study stops at once, naming the address, instead of waiting on Ray's retries.
While a study waits for its tasks, the head's address is probed again every
:data:`WAIT_SECONDS`; a head that does not answer for :data:`HEAD_GRACE` seconds (or an error
of Ray's own that is not a run's) ends the study with :class:`ClusterLost`, before Ray's own
timeout (60 s) ends the process.
"""

from __future__ import annotations

import ipaddress
import logging
import os
import socket
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from server.studies.executors import ClusterLost
from server.studies.spec import SpecError

MAX_RETRIES = 3
"""Times a task is tried again when its worker or node dies."""

CONNECT_TIMEOUT = 3.0
"""Seconds a TCP probe of the head's address may take."""

WAIT_SECONDS = 1.0
"""Seconds between two probes of the head while no task finishes."""

HEAD_GRACE = 10.0
"""Seconds the head may stay unreachable before the study gives up on the cluster."""


def _run_on_node(config: dict[str, Any], plugins: Sequence[str]) -> dict[str, Any]:
    """One run inside a Ray task, with the study's ``plugins`` imported (a file must be at the
    same path on every node; a module installed there): ``where`` names the node's address
    and the worker's pid."""
    import ray

    from server.cli import load_plugins
    from server.studies.evaluate import run_one
    from sim.parallel import set_threads

    os.environ["SWARMLAB_NODE"] = ray.util.get_node_ip_address()
    load_plugins([name for name in plugins if name not in _loaded])
    _loaded.update(plugins)
    set_threads(1)
    return run_one(config)


_loaded: set[str] = set()
"""The plug-ins this Ray worker process imported already."""


def loopback_host(address: str) -> str | None:
    """The host of ``HOST:PORT`` when it is a loopback address, else None."""
    host = address.rpartition(":")[0]
    try:
        return host if ipaddress.ip_address(host).is_loopback else None
    except ValueError:
        return None


def split_address(address: str) -> tuple[str, int]:
    """``(host, port)`` of ``HOST:PORT`` (``[::1]:PORT`` for IPv6); SpecError otherwise."""
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise SpecError(f"--ray {address}: give 'auto' or HOST:PORT (e.g. 127.0.0.2:6379)")
    return host.strip("[]"), int(port)


def reachable(address: str, timeout: float = CONNECT_TIMEOUT) -> str | None:
    """None if something accepts a TCP connection at ``HOST:PORT`` within ``timeout`` seconds,
    else the reason."""
    try:
        with socket.create_connection(split_address(address), timeout=timeout):
            return None
    except OSError as err:
        return err.strerror or str(err) or type(err).__name__


def check_reachable(address: str) -> None:
    """SpecError naming ``address`` when nothing listens there."""
    reason = reachable(address)
    if reason is not None:
        port = split_address(address)[1]
        raise SpecError(
            f"--ray {address}: nothing answers at that address ({reason}); is the head "
            f"running (ray start --head --port={port}) and is the address right?"
        )


class HeadWatch:
    """Says when the head at ``address`` has not answered a probe for ``grace`` seconds.

    ``probe`` (default :func:`reachable`) returns None when the head answers; ``clock``
    (default ``time.monotonic``) gives seconds."""

    def __init__(
        self,
        address: str,
        *,
        grace: float = HEAD_GRACE,
        probe: Callable[[str], str | None] = reachable,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.address, self.grace = address, grace
        self._probe, self._clock = probe, clock
        self._silent_since: float | None = None

    def check(self) -> None:
        """Probe the head; ClusterLost once it has been silent for ``grace`` seconds."""
        reason = self._probe(self.address)
        if reason is None:
            self._silent_since = None
            return
        now = self._clock()
        if self._silent_since is None:
            self._silent_since = now
        elif now - self._silent_since >= self.grace:
            raise ClusterLost(
                f"the Ray head at {self.address} has not answered for "
                f"{now - self._silent_since:.0f} s ({reason})"
            )


class RayExecutor:
    """Runs on the Ray cluster at ``address`` (see the module docstring), each task with
    ``plugins`` imported."""

    def __init__(self, address: str, *, plugins: Sequence[str] = ()) -> None:
        if address != "auto":
            check_reachable(address)
        try:
            import ray
        except ImportError:
            raise SpecError("--ray: needs Ray: pip install 'swarmlab-py[cluster]'") from None
        os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
        options: dict[str, Any] = {}
        host = loopback_host(address)
        if host is not None:
            options["_node_ip_address"] = host
        try:
            ray.init(
                address=address,
                logging_level=logging.WARNING,
                log_to_driver=False,
                configure_logging=False,
                **options,
            )
        except (ConnectionError, ValueError, RuntimeError) as err:
            raise SpecError(f"--ray {address}: cannot join the cluster ({err})") from None
        self._ray = ray
        self._plugins = list(plugins)
        self._watch = HeadWatch(address if address != "auto" else _gcs_address(ray))
        self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._task = ray.remote(num_cpus=1, max_retries=MAX_RETRIES)(_run_on_node)

    def run(self, configs: Sequence[dict[str, Any]]) -> Iterator[tuple[int, dict[str, Any]]]:
        """Submit every config as a task and yield results as they finish; ClusterLost when
        the head goes away or Ray fails (a run's own error is raised as it is)."""
        ray = self._ray
        refs = [self._task.remote(config, self._plugins) for config in configs]
        index = {ref: i for i, ref in enumerate(refs)}
        pending = list(refs)
        try:
            while pending:
                try:
                    done, pending = ray.wait(pending, num_returns=1, timeout=WAIT_SECONDS)
                    results = [(index[ref], ray.get(ref)) for ref in done]
                except ray.exceptions.RayTaskError:
                    raise
                except (ray.exceptions.RayError, ConnectionError) as err:
                    lost = f"the Ray cluster at {self._watch.address} failed: {err}"
                    raise ClusterLost(lost) from err
                if not done:
                    self._watch.check()
                yield from results
        finally:
            for ref in pending:
                ray.cancel(ref)

    def close(self) -> None:
        """Leave the cluster (the cluster itself keeps running)."""
        self._ray.shutdown()


def _gcs_address(ray: Any) -> str:
    """The head's address of the cluster joined with ``auto``."""
    return str(ray.get_runtime_context().gcs_address)
