"""Generated scenarios: `random_network(n_robots, seed, ...) -> Scenario`.

A ring (every robot linked to its two neighbours) plus random chords, so that
every robot has 2 to 4 neighbours; weights, gains and initial joints drawn
from a seeded generator, so that a (n_robots, seed) pair is one network on
every machine.  Used by the benchmark and the tests; the result is an ordinary
validated `Scenario` (built with `scenario_from_dict`).
"""

from __future__ import annotations

import numpy as np

from drakesync.scenario import DelayModel, Scenario, scenario_from_dict

MAX_NEIGHBOURS = 4
WEIGHT_RANGE = (0.05, 0.3)     # K_ij
KP_RANGE = (10.0, 18.0)        # as the paper's Table 1
KD_RANGE = (15.0, 25.0)
Q0_RANGE_RAD = (-2.5, 2.5)


def random_graph(n_robots: int, rng: np.random.Generator) -> list[tuple[int, int]]:
    """Undirected edges (i < j, 0-based) of a ring plus random chords: each
    robot gets a target of 2-4 neighbours, chords join robots below their
    targets (some may stay at 2 when no partner is left)."""
    edges = {tuple(sorted((i, (i + 1) % n_robots))) for i in range(n_robots) if n_robots > 1}
    edges = {e for e in edges if e[0] != e[1]}
    degree = np.zeros(n_robots, dtype=int)
    for i, j in edges:
        degree[i] += 1
        degree[j] += 1
    target = rng.integers(2, MAX_NEIGHBOURS + 1, size=n_robots)
    for i in rng.permutation(n_robots):
        while degree[i] < target[i]:
            free = [j for j in np.flatnonzero(degree < target)
                    if j != i and tuple(sorted((i, j))) not in edges]
            if not free:
                break
            j = int(rng.choice(free))
            edges.add(tuple(sorted((int(i), j))))
            degree[i] += 1
            degree[j] += 1
    return sorted(edges)


def random_network(
    n_robots: int,
    seed: int,
    *,
    delay: float = 0.5,
    per_link_delays: bool = False,
    model: DelayModel = DelayModel.PAPER,
    period: float = 0.01,
    duration: float = 30.0,
    n_joints: int = 2,
) -> Scenario:
    """A random network of `n_robots` shipped 2-link arms.

    delay: the uniform delay τ (s); with `per_link_delays` every directed
      link instead gets its own delay, a random whole number of periods in
      [0, delay] (zero-step links included).
    model: `paper` or `local`; period h and duration in seconds.
    Weights K_ij uniform in WEIGHT_RANGE (β = K), Kp and Kd per robot
    uniform in KP_RANGE, KD_RANGE, Λ = 2, q0 uniform in Q0_RANGE_RAD, the
    default trajectory q_d = sin t.
    """
    rng = np.random.default_rng(seed)
    weights = np.zeros((n_robots, n_robots))
    for i, j in random_graph(n_robots, rng):
        weights[i, j] = weights[j, i] = round(float(rng.uniform(*WEIGHT_RANGE)), 3)
    q0 = rng.uniform(*Q0_RANGE_RAD, size=(n_robots, n_joints)).round(3)
    communication = {"period": period, "model": model}
    if per_link_delays:                # every link's own delay (communication.delay is not read)
        max_steps = int(round(delay / period))
        steps = rng.integers(0, max_steps + 1, size=(n_robots, n_robots))
        communication["link_delays"] = (steps * period * (weights > 0)).round(9).tolist()
    else:
        communication["delay"] = delay
    raw = {
        "name": f"random{n_robots}-seed{seed}",
        "robots": [{"name": f"robot{i + 1}", "q0": q0[i].tolist()} for i in range(n_robots)],
        "gains": {
            "kp": rng.uniform(*KP_RANGE, size=n_robots).round(2).tolist(),
            "kd": rng.uniform(*KD_RANGE, size=n_robots).round(2).tolist(),
            "lambda": 2.0,
        },
        "network": {"weights": weights.tolist()},
        "communication": communication,
        "simulation": {"duration": duration},
    }
    return scenario_from_dict(raw, origin=raw["name"])
