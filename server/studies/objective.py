"""Objectives of a tuning: Vásárhelyi et al.'s fitness, or a weighted sum of run summaries.

**vasarhelyi2018** follows the fitness of Vásárhelyi et al., "Optimized flocking of autonomous
drones in confined environments", Science Robotics 3(20), 2018 (Materials and Methods, "Order
parameters" and "Fitness functions"). Order parameters of one run (time averages over the run):

=============  =====================================================================================
φ_vel [m/s]    mean speed: time mean of ``speed_mean`` (paper: (1/T)(1/N) ∫ Σ_i |v_i| dt)
φ_corr         velocity correlation: time mean of ``order``, which is the paper's formula
               (1/(N(N−1))) Σ_{i≠j} v̂_i·v̂_j
φ_coll         collision ratio: colliding pairs over all N(N−1)/2 pairs, over every step
               (``totals.agent_collision_steps``); a pair collides below 2 ``swarm.r_coll``
               here, below r_coll in the paper, where r_coll is a pair distance
φ_wall         ratio of agents touching an obstacle (surface closer than ``swarm.r_coll``),
               over every step (``totals.obstacle_collision_steps``)
φ_disc         mean number of disconnected agents: agents without any neighbour in the metric
               graph (``swarm.r``, ``swarm.max_neig``, as ``union``), over the samples
φ_cluster      smallest, over the samples, size of the largest connected cluster [agents]
=============  =====================================================================================

Transfer functions (each in [0, 1], 1 is best): F1(φ, φ0, d) = 0 for φ ≤ φ0 − d,
½(1 + cos(π (φ − φ0)/d)) up to φ0, 1 beyond (a smooth step reaching 1 at φ0);
F3(φ, a) = a² / (φ + a)² (1 at φ = 0, ¼ at φ = a). The fitness is the product
F = F_speed F_coll F_wall F_corr F_disc F_cluster with F_speed = F1(φ_vel, v_flock, v_tol),
F_coll = F3(φ_coll, a_tol), F_wall = F3(φ_wall, a_tol), F_corr = Θ(φ_corr) φ_corr,
F_disc = F3(φ_disc, disc_tol), F_cluster = F3(N − φ_cluster, cluster_tol). Defaults: v_flock =
the base's ``swarm.v_ref``, a_tol = 3e-5 (the paper's value), disc_tol = cluster_tol = 1 agent,
and v_tol = v_flock: F_speed then rises from 0 at rest to 1 at v_flock. The paper's v_tol
(1.5 m/s) scores a flock that is not within 1.5 m/s of v_flock on average 0, whatever its
other terms; SwarmLab's runs start at rest and the paper use case's Vasarhelyi flock averages
about half of v_ref over 30 s, so the paper's value would leave the search a flat zero
(give ``v_tol = 1.5`` for it).

Where a term has no counterpart here:

- walls: SwarmLab's use case has no arena wall; the obstacles confine the flock, so φ_wall
  counts obstacle contacts as a ratio (as CoFlyers does), and F_wall is F3 of it with a_tol.
  The paper measures how far agents are beyond the arena wall, with a Gaussian of width r_tol.
- disconnected agents and clusters: the paper's communication range is the metric graph's
  radius ``swarm.r`` (with its topological cap) here; the tolerances of F_disc and F_cluster
  are this module's choice (one agent), since the two terms only guard cohesion.

**weighted**: Σ_k w_k x_k over summary keys ``series.stat`` (stat: min, mean or final of a
series of ``swarmlab run``'s summary, e.g. ``order.mean``) and ``totals.name`` (a run total,
e.g. ``totals.agent_collision_steps``). Every objective is maximised: give a negative weight to
minimise. A string ``"order.mean"`` is a one-key objective, ``"-totals.agent_collision_steps"``
its negation. A weighted objective may also ``keep`` keys at the base's level: with ``keep =
{"order.mean" = 50}`` every unit that a run's mean order falls below the base's (trial 0's,
its mean over the seeds) costs 50; a key above the base's costs nothing. ``{"order.mean" =
{weight = 50, margin = 0.03}}`` lets it fall 0.03 below the base's for free. The base's values
are filled in once trial 0 has flown (:func:`with_reference`); until then nothing is kept.

Each objective is evaluated per seed, then averaged over the seeds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from sim.simulation import METRIC_NAMES

STATS = ("min", "mean", "final")
TOTALS = (
    "agent_collision_steps",
    "obstacle_collision_steps",
    "min_agent_distance",
    "min_obstacle_distance",
)


def order_parameters(
    *,
    time_mean: Mapping[str, float],
    totals: Mapping[str, float],
    pos: npt.NDArray[np.float64],
    steps: int,
    n_agents: int,
    r: float | None,
    max_neig: int | None,
) -> dict[str, float]:
    """The six order parameters of one run (definitions in the module docstring).

    Args:
        time_mean: time means of the ``speed_mean`` and ``order`` series.
        totals: the run's totals (``RunRecord.totals``).
        pos: (T, N, 3) sampled positions, NED [m].
        steps: steps simulated; ``n_agents``: N; ``r``, ``max_neig``: the metric graph's rule.
    """
    pairs = n_agents * (n_agents - 1) / 2
    phi_coll = totals["agent_collision_steps"] / (steps * pairs) if pairs and steps else 0.0
    phi_wall = totals["obstacle_collision_steps"] / (steps * n_agents) if steps else 0.0
    disconnected, largest = cohesion(pos, r, max_neig)
    corr = time_mean["order"]
    return {
        "phi_vel": time_mean["speed_mean"],
        "phi_corr": corr if math.isfinite(corr) else 0.0,
        "phi_coll": phi_coll,
        "phi_wall": phi_wall,
        "phi_disc": float(disconnected.mean()) if disconnected.size else 0.0,
        "phi_cluster": float(largest.min()) if largest.size else float(n_agents),
    }


DENSE_AGENTS = 256
"""Up to this many agents, :func:`cohesion` works on dense (frames, N, N) arrays."""


def cohesion(
    pos: npt.NDArray[np.float64], r: float | None, max_neig: int | None
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Per frame of (T, N, 3) positions: the number of agents without a neighbour in the
    undirected metric graph (SwarmLab's, as the ``union`` metric uses: 0 < d <= r, the
    ``max_neig`` nearest, A or Aᵀ), and the largest cluster's size.

    Small swarms take every frame at once: neighbours are the other agents at 0 < d <= r
    among the ``max_neig`` nearest, the graph is A or Aᵀ, and clusters come from repeated
    squaring of the reachability matrix (log2 N products). Larger ones go frame by frame
    (a k-d tree, scipy's connected components).
    """
    t, n = pos.shape[0], pos.shape[1]
    if n > DENSE_AGENTS:
        isolated, largest = np.empty(t, np.int64), np.empty(t, np.int64)
        for k, frame in enumerate(pos):
            graph = _sparse_graph(frame, r, max_neig)
            isolated[k] = np.count_nonzero(np.diff((graph + graph.T).indptr) == 0)
            largest[k] = np.bincount(connected_components(graph, directed=False)[1]).max()
        return isolated, largest
    dist = np.linalg.norm(pos[:, :, None, :] - pos[:, None, :, :], axis=-1)  # (T, N, N)
    adj = dist > 0
    if r is not None:
        adj &= dist <= r
    if max_neig is not None and max_neig < n - 1:
        ranked = np.where(adj, dist, np.inf)
        rank = np.argsort(np.argsort(ranked, axis=-1, kind="stable"), axis=-1)
        adj &= rank < max_neig
    adj |= np.swapaxes(adj, 1, 2)
    isolated = np.count_nonzero(~adj.any(axis=-1), axis=-1)
    reach = (adj | np.eye(n, dtype=bool)).astype(np.float32)
    for _ in range(max(1, int(np.ceil(np.log2(max(n, 2)))))):
        reach = (reach @ reach > 0).astype(np.float32)
    return isolated.astype(np.int64), reach.sum(axis=-1).max(axis=-1).astype(np.int64)


def _sparse_graph(
    frame: npt.NDArray[np.float64], r: float | None, max_neig: int | None
) -> sp.csr_array:
    """Directed (N, N) graph of one frame: row j holds the ``max_neig`` nearest others at
    0 < d <= r (a k-d tree query)."""
    n = frame.shape[0]
    k = min(n, (max_neig if max_neig is not None else n - 1) + 1)
    dist, idx = cKDTree(frame).query(frame, k=k, distance_upper_bound=np.inf if r is None else r)
    dist, idx = dist.reshape(n, k), idx.reshape(n, k)
    keep = (dist > 0) & np.isfinite(dist)
    rows = np.broadcast_to(np.arange(n)[:, None], idx.shape)[keep]
    return sp.csr_array((np.ones(rows.size), (rows, idx[keep])), shape=(n, n))


def smooth_step(phi: float, phi0: float, d: float) -> float:
    """F1(φ, φ0, d): 0 up to φ0 − d, ½(1 + cos(π (φ − φ0)/d)) up to φ0, then 1."""
    if phi <= phi0 - d:
        return 0.0
    if phi >= phi0:
        return 1.0
    return 0.5 * (1.0 + math.cos(math.pi * (phi - phi0) / d))


def tolerance(phi: float, a: float) -> float:
    """F3(φ, a) = a² / (φ + a)²: 1 at φ = 0, ¼ at φ = a."""
    return a * a / (phi + a) ** 2


@dataclass(frozen=True)
class Vasarhelyi2018:
    """Vásárhelyi et al.'s fitness (module docstring); ``v_flock`` None: the base's v_ref
    (:meth:`for_base`) [m/s]; ``v_tol`` None: v_flock [m/s]."""

    name: str = "vasarhelyi2018"
    v_flock: float | None = None
    v_tol: float | None = None
    a_tol: float = 3e-5
    disc_tol: float = 1.0
    cluster_tol: float = 1.0

    def for_base(self, v_ref: float) -> Vasarhelyi2018:
        """This fitness with v_flock the base configuration's ``v_ref`` [m/s] unless given
        (a study tuning ``swarm.v_ref`` keeps its target)."""
        return self if self.v_flock is not None else replace(self, v_flock=v_ref)

    def terms(self, result: Mapping[str, Any]) -> dict[str, float]:
        """F_speed ... F_cluster and their product F of one run's result."""
        phi = result["phi"]
        if self.v_flock is None:
            raise ValueError("v_flock: unset (call for_base with the base's v_ref)")
        v_flock = self.v_flock
        v_tol = self.v_tol if self.v_tol is not None else v_flock
        terms = {
            "F_speed": smooth_step(phi["phi_vel"], v_flock, v_tol),
            "F_coll": tolerance(phi["phi_coll"], self.a_tol),
            "F_wall": tolerance(phi["phi_wall"], self.a_tol),
            "F_corr": max(phi["phi_corr"], 0.0),
            "F_disc": tolerance(phi["phi_disc"], self.disc_tol),
            "F_cluster": tolerance(result["n_agents"] - phi["phi_cluster"], self.cluster_tol),
        }
        terms["F"] = math.prod(terms.values())
        return terms

    def value(self, result: Mapping[str, Any]) -> float:
        """The fitness of one run; a diverged run scores 0."""
        if result["status"] != "done":
            return 0.0
        return self.terms(result)["F"]


@dataclass(frozen=True)
class Keep:
    """A key held at the base's level: each unit below the base's value, less ``margin``,
    costs ``weight``."""

    weight: float
    margin: float = 0.0


@dataclass(frozen=True)
class Weighted:
    """Σ weight × summary value over keys ``series.stat`` and ``totals.name``, minus, for
    each key of ``keep``, its cost of falling below ``reference`` (the base's value of that
    key; None: not known yet, nothing is kept)."""

    name: str
    weights: dict[str, float] = field(default_factory=dict)
    keep: dict[str, Keep] = field(default_factory=dict)
    reference: dict[str, float] | None = None

    def value(self, result: Mapping[str, Any]) -> float:
        """The weighted sum for one run, less its shortfalls; NaN when a value is undefined
        or the run diverged."""
        if result["status"] != "done":
            return math.nan
        total = sum(w * summary_value(result, key) for key, w in self.weights.items())
        return float(total - self.shortfall(result))

    def shortfall(self, result: Mapping[str, Any]) -> float:
        """Σ weight × (reference − margin − value) over the kept keys below that."""
        if self.reference is None:
            return 0.0
        return sum(
            keep.weight * max(0.0, self.reference[key] - keep.margin - summary_value(result, key))
            for key, keep in self.keep.items()
            if math.isfinite(self.reference.get(key, math.nan))
        )

    def with_reference(self, base_runs: list[Mapping[str, Any]]) -> Weighted:
        """This objective keeping its ``keep`` keys at their mean over ``base_runs`` (the
        base's runs, one per seed; those that diverged are left out)."""
        done = [run for run in base_runs if run["status"] == "done"]
        if not self.keep or not done:
            return self
        reference = {
            key: float(np.mean([summary_value(run, key) for run in done])) for key in self.keep
        }
        return replace(self, reference=reference)


Objective = Vasarhelyi2018 | Weighted


def summary_value(result: Mapping[str, Any], key: str) -> float:
    """The value of ``series.stat`` or ``totals.name`` in one run's result."""
    head, _, tail = key.rpartition(".")
    if head == "totals":
        return float(result["totals"][tail])
    return float(result["summary"][head][tail])


def check_key(key: str) -> None:
    """ValueError unless ``key`` is ``series.stat`` (a known series) or ``totals.name``."""
    head, dot, tail = key.rpartition(".")
    if not dot:
        raise ValueError(f"{key!r}: expected series.stat (e.g. order.mean) or totals.name")
    if head == "totals":
        if tail not in TOTALS:
            raise ValueError(f"{key!r}: unknown total; known: {', '.join(TOTALS)}")
        return
    if head not in METRIC_NAMES:
        raise ValueError(f"{key!r}: unknown series {head!r}; known: {', '.join(METRIC_NAMES)}")
    if tail not in STATS:
        raise ValueError(f"{key!r}: unknown statistic {tail!r}; known: {', '.join(STATS)}")


def parse_objective(value: Any) -> Objective:
    """One objective from a spec: ``"vasarhelyi2018"``, ``"order.mean"``, ``"-key"``, a table
    ``{name = "vasarhelyi2018", v_tol = 2}`` or ``{name = "fast", weights = {...}}``."""
    if isinstance(value, str):
        if value == "vasarhelyi2018":
            return Vasarhelyi2018()
        sign, key = (-1.0, value[1:]) if value.startswith("-") else (1.0, value)
        check_key(key)
        return Weighted(name=value, weights={key: sign})
    if not isinstance(value, Mapping):
        raise ValueError("an objective is a name, a summary key or a table")
    table = dict(value)
    if table.get("name") == "vasarhelyi2018" and "weights" not in table:
        options = {k: v for k, v in table.items() if k != "name"}
        known = set(Vasarhelyi2018.__dataclass_fields__) - {"name"}
        unknown = sorted(set(options) - known)
        if unknown:
            raise ValueError(f"{unknown[0]}: unknown option; known: {', '.join(sorted(known))}")
        for key, number in options.items():
            if not (isinstance(number, int | float) and not isinstance(number, bool)):
                raise ValueError(f"{key}: must be a number")
            if not (math.isfinite(number) and number > 0):
                raise ValueError(f"{key}: must be a finite number > 0")
        return Vasarhelyi2018(**{k: float(v) for k, v in options.items()})
    weights = table.get("weights")
    unknown = sorted(set(table) - {"name", "weights", "keep"})
    if unknown:
        raise ValueError(f"{unknown[0]}: unknown field; an objective has name, weights and keep")
    if not isinstance(weights, Mapping) or not weights:
        raise ValueError("weights: give a table of summary key -> weight")
    keep = table.get("keep", {})
    if not isinstance(keep, Mapping):
        raise ValueError("keep: give a table of summary key -> weight per unit below the base")
    name = table.get("name") or "weighted"
    if not isinstance(name, str):
        raise ValueError("name: must be a string")
    return Weighted(
        name=name,
        weights=_key_weights("weights", weights),
        keep=_keep_weights(keep),
    )


def _key_weights(table: str, weights: Mapping[str, Any]) -> dict[str, float]:
    """``weights`` (summary key -> number) checked; ValueError naming ``table.key``."""
    for key in weights:
        check_key(key)
    return {key: _finite(f"{table}.{key}", weight) for key, weight in weights.items()}


def _finite(name: str, value: Any) -> float:
    """``value`` as a float; ValueError naming ``name`` unless it is a finite number."""
    if not (isinstance(value, int | float) and not isinstance(value, bool)):
        raise ValueError(f"{name}: must be a number")
    if not math.isfinite(value):
        raise ValueError(f"{name}: must be finite")
    return float(value)


def _keep_weights(keep: Mapping[str, Any]) -> dict[str, Keep]:
    """``keep`` (summary key -> cost per unit below the base, or a table of ``weight`` and
    ``margin``) checked: costs above 0, margins at least 0."""
    out = {}
    for key, value in keep.items():
        check_key(key)
        table = dict(value) if isinstance(value, Mapping) else {"weight": value}
        unknown = sorted(set(table) - {"weight", "margin"})
        if unknown:
            raise ValueError(f"keep.{key}.{unknown[0]}: unknown field; give weight and margin")
        name = f"keep.{key}" if not isinstance(value, Mapping) else f"keep.{key}.weight"
        weight = _finite(name, table.get("weight"))
        margin = _finite(f"keep.{key}.margin", table.get("margin", 0.0))
        if not weight > 0:
            raise ValueError(f"{name}: must be above 0 (the cost of each unit below the base)")
        if margin < 0:
            raise ValueError(f"keep.{key}.margin: must be at least 0")
        out[key] = Keep(weight, margin)
    return out


def parse_objectives(value: Any) -> list[Objective]:
    """One objective, or a list of several (each maximised; a Pareto front)."""
    if isinstance(value, list | tuple):
        if not value:
            raise ValueError("give at least one objective")
        objectives = [parse_objective(item) for item in value]
        names = [o.name for o in objectives]
        if len(set(names)) != len(names):
            raise ValueError(f"objective names must differ: {names}")
        return objectives
    return [parse_objective(value)]


def for_base(objectives: list[Objective], v_ref: float) -> list[Objective]:
    """The objectives with the base configuration's values filled in (``v_ref`` [m/s])."""
    return [o.for_base(v_ref) if isinstance(o, Vasarhelyi2018) else o for o in objectives]


def with_reference(
    objectives: list[Objective], base_runs: list[Mapping[str, Any]]
) -> list[Objective]:
    """The objectives keeping their ``keep`` keys at the base's level, from ``base_runs``
    (trial 0's runs, one per seed)."""
    return [o.with_reference(base_runs) if isinstance(o, Weighted) else o for o in objectives]


