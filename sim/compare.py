"""Two swarms side by side: the paper's comparison of two algorithms, made visible (an addition).

SwarmLab compares Olfati-Saber and Vasarhelyi by running the same use case twice (the paper's
Fig. 7). With ``compare.algorithm`` set, the live viewer flies a second swarm beside the
first: the same configuration (same start positions, seed, forest, course and shared swarm
parameters, each algorithm with its own section's gains), with only ``swarm.algorithm``
replaced. The two swarms do not see each other: each is a simulation of its own, stepped in
lockstep, drawn in one scene and coloured by algorithm, with both metric series in the plots.

The second swarm flies in a lane of its own, east of the first (:mod:`sim.lanes`).

Off by default (``compare.algorithm`` unset); then nothing changes. Runs other than the live
session (``swarmlab run``, REST runs, studies) fly the first swarm only; ``second_swarm``
gives the other's configuration, which runs as any configuration does.
"""

from __future__ import annotations

from sim._params import FrozenModel, param


class CompareParams(FrozenModel):
    """A second swarm from the same start with another algorithm (live viewer only)."""

    algorithm: str | None = param(
        None,
        "Fly a second swarm from the same start with this algorithm beside the first, in the "
        "live viewer (unset: one swarm)",
        title="Compare with",
    )


def second_swarm_data(data: dict[str, object], algorithm: str) -> dict[str, object]:
    """The plain data of the second swarm's configuration: ``data`` (a Config's JSON form)
    with ``swarm.algorithm`` replaced and no comparison of its own."""
    swarm = dict(data.get("swarm", {}))  # type: ignore[call-overload]
    swarm["algorithm"] = algorithm
    return {**data, "swarm": swarm, "compare": {"algorithm": None}}
