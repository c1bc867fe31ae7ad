"""The sampled loop's own exact margin (issue 21 item 2): root counts by the
argument principle against the eigenvalues of a lifted period-to-period
map built here from the specification's recurrences (4 states per robot,
as the exact engine), the reference margins of the paper scenario and the
exact engine at the first unstable delay."""

import numpy as np
import pytest
import scipy.linalg

from drakesync.analysis import report, sampled
from drakesync.network import Network
from drakesync.scenario import load_scenario, with_overrides
from drakesync.simulate import simulate

# Λ -> (largest stable, smallest unstable) uniform delay in periods, h = 0.01 s (issue 21).
PAPER_SAMPLED = {0.5: (90, 91), 1.0: (109, 110), 2.0: (239, 240)}


def lifted_matrix(net: Network, *, joint: int, model: str, steps: dict) -> np.ndarray:
    """The period map of the whole sampled loop on (x, ẋ, z1, z2) per robot
    and the message rings of q and e2 (depth D + 2), as the exact engine
    advances it: messages m_i(t_k) = [x_i(k), e2_i(t_k⁻)], held inputs from
    them (docs/specification.md)."""
    N, h = net.n_robots, net.period
    kp, kd, lam = (g[:, joint] for g in (net.kp, net.kd, net.lam))
    local = model == "local"
    b = net.beta.sum(axis=1) if local else np.zeros(N)
    g = net.K.sum(axis=1) + lam if local else np.zeros(N)
    depth = 2 * max(steps.values()) + 3
    ns = 4 * N + 2 * N * depth + N           # states, rings of q and e2, u_e of the last period
    idx_s = lambda i, c: 4 * i + c            # noqa: E731
    idx_q = lambda d, i: 4 * N + d * N + i    # noqa: E731  (d: periods ago, 0 = now)
    idx_e = lambda d, i: 4 * N + N * depth + d * N + i  # noqa: E731
    idx_u = lambda i: 4 * N + 2 * N * depth + i  # noqa: E731
    T = np.zeros((ns, ns))
    now_q = np.zeros((N, ns))
    now_e = np.zeros((N, ns))
    for i in range(N):
        now_q[i, idx_s(i, 0)] = 1.0
        now_e[i, idx_s(i, 0)] = b[i]
        now_e[i, idx_u(i)] = 1.0

    def q_at(d, i):
        return now_q[i] if d == 0 else np.eye(ns)[idx_q(d - 1, i)]

    def e_at(d, i):
        return now_e[i] if d == 0 else np.eye(ns)[idx_e(d - 1, i)]

    ue, uc = np.zeros((N, ns)), np.zeros((N, ns))
    for link in net.links:
        i, j, S = link.receiver, link.sender, steps[(link.sender, link.receiver)]
        beta, K = net.beta[i, j], net.K[i, j]
        if local:
            ue[i] -= beta * q_at(S, j)
            uc[i] -= K * e_at(S, j)
        else:
            ue[i] += beta * (q_at(S, i) - q_at(S, j))
            uc[i] += K * (e_at(S, i) - e_at(S, j))
    for i in range(N):
        incoming = [steps[(link.sender, i)] for link in net.incoming(i)]
        if not local and incoming:
            uc[i] += lam[i] * e_at(max(incoming), i)
    for i in range(N):
        A = np.zeros((6, 6))
        A[0, 1] = 1.0
        A[1, :] = [-kp[i] - kd[i] * lam[i] + (g[i] - kd[i]) * b[i], -kd[i] - lam[i], -kp[i] * lam[i], -kp[i],
                   g[i] - kd[i], 1.0]
        A[2, 0] = 1.0
        A[3, 0], A[3, 4] = b[i], 1.0
        E = scipy.linalg.expm(A * h)
        rows = [idx_s(i, c) for c in range(4)]
        T[rows] = E[:4, :4] @ np.eye(ns)[rows] + np.outer(E[:4, 4], ue[i]) + np.outer(E[:4, 5], uc[i])
        T[idx_u(i)] = ue[i]
        for d in range(depth - 1, 0, -1):
            T[idx_q(d, i)] = np.eye(ns)[idx_q(d - 1, i)]
            T[idx_e(d, i)] = np.eye(ns)[idx_e(d - 1, i)]
        T[idx_q(0, i)], T[idx_e(0, i)] = now_q[i], now_e[i]
    return T


def lifted_unstable(net, *, joint=0, model, steps) -> int:
    """Eigenvalues of the lift outside the circle, less the structural one
    at z = 1 of the four-state form (z1 → z1 − c/Λ, z2 → z2 + c)."""
    ev = np.linalg.eigvals(lifted_matrix(net, joint=joint, model=model, steps=steps))
    return int(np.sum(np.abs(ev) > 1 + 1e-9))


def _random_network(paper_yaml, seed, *, weight, kd=None):
    rng = np.random.default_rng(seed)
    W = np.where(rng.random((3, 3)) < 0.6, rng.uniform(0.2, weight, (3, 3)), 0.0)
    np.fill_diagonal(W, 0.0)
    W[1, 0] = W[1, 0] or 1.0                      # a spanning tree from robot 1
    W[2, 1] = W[2, 1] or 1.0
    overrides = {"network.weights": W.tolist(), "gains.lambda": float(rng.uniform(0.3, 3.0)),
                 "communication.delay": 0.1, "communication.period": 0.05, "simulation.log_period": 0.05}
    return load_scenario(paper_yaml, overrides=overrides | ({} if kd is None else {"gains.kd": kd}))


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("model, weight, kd", [("paper", 2.0, None), ("local", 2.0, None),
                                               ("local", 15.0, 5.0)])
def test_root_count_matches_the_lifted_map(paper_yaml, seed, model, weight, kd):
    """Random directed graphs (unequal gains: the paper's), per-link delays
    of 1–40 periods of 0.05 s: the argument principle counts the lifted
    map's roots outside the unit circle exactly, stable or not (the local
    model with strong links and little damping has up to 20)."""
    net = Network.from_scenario(_random_network(paper_yaml, seed, weight=weight, kd=kd))
    rng = np.random.default_rng(100 + seed)
    for _ in range(3):
        steps = {(link.sender, link.receiver): int(rng.integers(1, 41)) for link in net.links}
        loop = sampled.sampled_loop(net, joint=0, model=model, steps=steps)
        assert sampled.unstable_roots(loop) == lifted_unstable(net, model=model, steps=steps)


@pytest.mark.parametrize("weights", [[[0, 0, 0], [2, 0, 0], [0, 2, 0]],       # a Jordan block
                                     [[0, 2, 0], [0, 0, 2], [2, 0, 0]],       # complex modes
                                     [[0, 3, 3], [3, 0, 3], [3, 3, 0]]])      # symmetric
def test_modal_root_count_matches_the_lifted_map(paper_yaml, weights):
    """Equal gains, one delay: the loop splits into Laplacian modes (a
    Jordan block and complex modes included) and each is counted alone."""
    s = load_scenario(paper_yaml, overrides={"network.weights": weights, "gains.kp": 15, "gains.kd": 20,
                                            "gains.lambda": 1.0})
    net = Network.from_scenario(s)
    for S in (20, 45, 115):
        steps = {(link.sender, link.receiver): S for link in net.links}
        loop = sampled.sampled_loop(net, joint=0, steps=steps)
        assert loop.modes is not None
        assert sampled.unstable_roots(loop) == lifted_unstable(net, model="paper", steps=steps)


@pytest.mark.parametrize("lam", sorted(PAPER_SAMPLED))
def test_paper_scenario_sampled_margin(paper_yaml, lam):
    """The sampled loop of the paper scenario is stable up to 90 / 109 / 239
    periods and unstable from 91 / 110 / 240 (continuous margins 0.9136 /
    1.1017 / 2.4148 s): every verdict reads this, not the continuous model."""
    net = Network.from_scenario(load_scenario(paper_yaml, overrides={"gains.lambda": lam}))
    margin = sampled.sampled_margin(net, model="paper")
    assert (margin.periods, margin.unstable_periods) == PAPER_SAMPLED[lam]
    assert margin.tau == pytest.approx(PAPER_SAMPLED[lam][0] * 0.01)
    assert margin.stable_at_scenario_delay                     # 0.5 s
    at_margin = load_scenario(paper_yaml, overrides={"gains.lambda": lam,
                                                     "communication.delay": margin.unstable_periods * 0.01})
    unstable = sampled.sampled_margin(Network.from_scenario(at_margin), model="paper")
    assert unstable.stable_at_scenario_delay is False and unstable.unstable_roots_at_scenario_delay == 2


def test_local_model_is_stable_for_every_delay_by_the_torus_test(paper_yaml):
    """The return difference has no zero on the torus |z| = |w| = 1: the
    root count of every delay is that of n = 0 (stable); spot checks."""
    net = Network.from_scenario(load_scenario(paper_yaml, overrides={"communication.model": "local"}))
    margin = sampled.sampled_margin(net, model="local")
    assert margin.stable_for_every_delay and margin.torus_radius < 1
    for S in (1, 150, 400):
        steps = {(link.sender, link.receiver): S for link in net.links}
        assert sampled.unstable_roots(sampled.sampled_loop(net, joint=0, model="local", steps=steps)) == 0


def test_torus_test_on_per_link_delays(diagrams_dir):
    """ring5 (per-link delays 0.1–0.5 s, multiples 2–10 of 0.05 s): stable
    for every delay on its ray by the torus test (radius 0.934); the paper
    scenario at Λ = 2, unstable from 240 periods, fails it (1.046)."""
    ring = Network.from_scenario(load_scenario(diagrams_dir / "ring5.yaml"))
    assert sampled.torus_radius(ring) == pytest.approx(0.9339, abs=1e-3)
    assert all(sampled.unstable_at(ring, n) == 0 for n in (0, 1, 3))
    paper = Network.from_scenario(load_scenario(diagrams_dir / "paper.yaml"))
    assert sampled.torus_radius(paper) > 1


def test_exact_engine_diverges_one_period_past_the_sampled_margin(paper_yaml):
    """Λ = 0.5: at 0.91 s (continuous margin 0.9136 s: "stable" there) the
    exact engine's homogeneous run diverges within 3000 s; at 0.90 s the
    error stays below its start."""
    base = load_scenario(paper_yaml, overrides={"gains.lambda": 0.5, "trajectory.amplitude": 0.0,
                                                "simulation.duration": 3000.0, "simulation.log_period": 1.0,
                                                "simulation.engine": "exact"})
    runs = {S: simulate(with_overrides(base, {"communication.delay": S * 0.01})) for S in (90, 91)}
    assert runs[91].metrics.diverged_at_s is not None
    assert runs[90].metrics.diverged_at_s is None
    error = np.abs(runs[90].q - runs[90].q_d[:, None, :]).max(axis=(1, 2))
    assert error[-1] < error[0]


@pytest.mark.parametrize("overrides, expected", [
    # Directed: the bracket was [1.49, 1.51] (a fitted rate −0.0004/s at 1.49 s, the true one +0.059/s).
    ({"network.weights": [[0, 1.97, 0], [0, 0, 1.59], [0.1, 0.57, 0]], "gains.lambda": 1.46}, (114, 115)),
    # A leader chain with only robot 3 displaced: the critical mode was never excited ([1.38, 1.40]).
    ({"network.weights": [[0, 0, 0], [2, 0, 0], [0, 1.75, 0]], "gains.kp": 15, "gains.kd": 20,
      "gains.lambda": 1.0, "robots": [{"name": "robot1", "q0": [0, 0]}, {"name": "robot2", "q0": [0, 0]},
                                      {"name": "robot3", "q0": [1, 1]}]}, (111, 112)),
])
def test_simulated_bracket_excites_every_mode(paper_yaml, overrides, expected):
    """The margin runs start from positions that excite every mode and run
    600 s on the exact engine: the bracket is the sampled loop's margin."""
    s = load_scenario(paper_yaml, overrides=overrides)
    margin = sampled.sampled_margin(Network.from_scenario(s)).as_dict()
    assert (margin["periods"], margin["unstable_periods"]) == expected
    sim = report.bracket_check(report.simulated_margin(s, guess=expected[1] * 0.01), margin)
    assert sim["bracket"] == pytest.approx([expected[0] * 0.01, expected[1] * 0.01])
    assert sim["agrees"] and report._simulated_cell(sim).endswith("(agrees)")
