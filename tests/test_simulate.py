"""Runs of the Diagram: exactness against scipy, the paper's behaviour,
metrics and result files."""

import json
import warnings

import numpy as np
import pytest
from paths import PAPER
from scipy.integrate import solve_ivp

from drakesync.results import RunStatus, compute_metrics, write_result
from drakesync.scenario import load_scenario
from drakesync.simulate import simulate

# The default arm (docs/specification.md): uniform rods, m = 1 kg, l = 1 m.
M1 = M2 = 1.0
L1 = L2 = 1.0
LC1, LC2 = L1 / 2, L2 / 2
I1, I2 = M1 * L1**2 / 12, M2 * L2**2 / 12
G = 9.81


def mass_matrix(q):
    c2 = np.cos(q[1])
    m11 = I1 + I2 + M1 * LC1**2 + M2 * (L1**2 + LC2**2 + 2 * L1 * LC2 * c2)
    m12 = I2 + M2 * (LC2**2 + L1 * LC2 * c2)
    return np.array([[m11, m12], [m12, I2 + M2 * LC2**2]])


def coriolis_times_v(q, v):
    h = -M2 * L1 * LC2 * np.sin(q[1])
    return np.array([h * (2 * v[0] * v[1] + v[1] ** 2), -h * v[0] ** 2])


def gravity(q):
    """g(q) for angles measured from +x towards +z, gravity along −z."""
    g2 = M2 * LC2 * G * np.cos(q[0] + q[1])
    return np.array([(M1 * LC1 + M2 * L1) * G * np.cos(q[0]) + g2, g2])


def delay_free_closed_loop(scenario, mass_scale):
    """The τ = 0 network of docs/specification.md as an ODE in (q, v, z1, z2) per robot."""
    N, n = scenario.n_robots, scenario.n_joints
    K = np.asarray(scenario.network.weights)
    kp = np.asarray(scenario.gains.kp, float).reshape(N, 1)
    kd = np.asarray(scenario.gains.kd, float).reshape(N, 1)
    lam = float(np.asarray(scenario.gains.lam).ravel()[0])
    degree = K.sum(axis=1)

    def rhs(t, y):
        y = y.reshape(N, 4, n)
        q, v, z1, z2 = y[:, 0], y[:, 1], y[:, 2], y[:, 3]
        q_d, qd_dot, qd_ddot = np.sin(t), np.cos(t), -np.sin(t)
        e2 = degree[:, None] * q - K @ q                          # (5), β = K
        coupling = degree[:, None] * e2 - K @ e2 + lam * e2       # Σ K_ij (e2_i − e2_j) + Λ e2_i
        e = (q - q_d) + lam * z1 + z2
        e_dot = (v - qd_dot) + lam * (q - q_d) + e2
        vdot_des = qd_ddot - kp * e - kd * e_dot - lam * (v - qd_dot) + coupling
        out = np.empty_like(y)
        for i in range(N):
            bias = coriolis_times_v(q[i], v[i]) + gravity(q[i])
            tau = mass_scale * (mass_matrix(q[i]) @ vdot_des[i] + bias)   # controller's model
            out[i, 1] = np.linalg.solve(mass_matrix(q[i]), tau - bias)   # (1)
        out[:, 0], out[:, 2], out[:, 3] = v, q - q_d, e2
        return out.ravel()

    y0 = np.zeros((N, 4, n))
    y0[:, 0] = [r.q0 for r in scenario.robots]
    return rhs, y0.ravel()


@pytest.mark.parametrize("controller, mass_scale",
                         [("python", 1.25), ("compiled", 1.0), ("compiled", 1.25)])
@pytest.mark.slow
def test_delay_free_run_equals_scipy(controller, mass_scale):
    """With model error (mass_scale ≠ 1) the arm's M, C, g no longer cancel:
    the hand-written ones must match the plant's."""
    duration = 5.0
    scenario = load_scenario(PAPER, overrides={
        "communication.delay": 0, "simulation.duration": duration,
        "controller_model.mass_scale": mass_scale, "simulation.controller": controller,
        "simulation.integrator.accuracy": 1e-7})
    result = simulate(scenario)
    rhs, y0 = delay_free_closed_loop(scenario, mass_scale)
    reference = solve_ivp(rhs, (0, duration), y0, method="DOP853", t_eval=result.t,
                          rtol=1e-12, atol=1e-12)
    q_ref = reference.y.reshape(3, 4, 2, -1)[:, 0].transpose(2, 0, 1)
    assert np.max(np.abs(result.q - q_ref)) < 1e-6
    assert np.max(np.abs(result.q[0] - y0.reshape(3, 4, 2)[:, 0])) == 0


def _run(**overrides):
    return simulate(load_scenario(PAPER, overrides=overrides))


@pytest.mark.parametrize("delay", [0.0, 0.5])
def test_paper_scenario_converges(delay):
    result = _run(**{"communication.delay": delay})
    assert result.status == "converged"
    assert result.metrics.final_tracking_error < 1e-4
    assert result.metrics.final_sync_error < 1e-4
    assert 0 < result.metrics.settling_time_s < 15


def test_one_second_delay_converges_in_sixty_seconds():
    result = _run(**{"communication.delay": 1.0, "simulation.duration": 60})
    assert result.metrics.final_tracking_error < 1e-3
    assert result.metrics.final_sync_error < 1e-3


def test_small_lambda_with_long_delay_diverges(tmp_path):
    result = _run(**{"communication.delay": 1.5, "gains.lambda": 0.5})
    assert result.status == "diverged"
    assert 0 < result.metrics.diverged_at_s < 30
    assert result.t[-1] <= result.metrics.diverged_at_s + 0.011
    write_result(result, tmp_path)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["status"] == "diverged"
    assert np.load(tmp_path / "result.npz")["q"].shape[1:] == (3, 2)


def test_local_model_keeps_a_tracking_offset():
    """Own signals current, received ones late: q_d(t) − q_d(t − τ) stays in
    e2 as a forcing term, so every robot lags the trajectory, each by its own
    amount (the gains differ).  Measured: tracking 0.217 rad, sync 0.073 rad."""
    result = _run(**{"communication.model": "local"})
    assert result.status == "bounded"
    m = result.metrics
    assert 0.15 < m.final_tracking_error < 0.3
    assert 0.03 < m.final_sync_error < m.final_tracking_error
    assert np.all(np.abs(result.q) < 4)


def test_metrics_by_hand():
    t = np.arange(0, 3.001, 0.5)
    q_d = np.zeros((len(t), 1))
    q = np.zeros((len(t), 2, 1))
    q[:, 0, 0] = [1, 0.5, 0.02, 0.005, 0.0005, 0.0002, 0.0001]
    m = compute_metrics(t=t, q=q, q_d=q_d, diverged_at=None, engine="diagram")
    assert m.final_tracking_error == 0.0005  # max over t >= 2
    assert m.final_sync_error == 0.0005
    assert m.settling_time_s == 1.5
    assert m.status == RunStatus.CONVERGED


def test_result_files_are_complete(tmp_path):
    result = _run(**{"simulation.duration": 0.5, "simulation.log_period": 0.05})
    write_result(result, tmp_path)
    data = np.load(tmp_path / "result.npz")
    T = len(data["t"])
    assert T == 11 and data["t"][-1] == pytest.approx(0.5)
    for key in ("q", "v", "e2", "tau"):
        assert data[key].shape == (T, 3, 2)
    assert data["q_d"].shape == (T, 2)
    np.testing.assert_allclose(data["q_d"][:, 0], np.sin(data["t"]), atol=1e-12)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    for key in ("final_tracking_error", "final_sync_error", "converged", "settling_time_s",
                "status", "sim_time_s", "wall_time_s", "build_time_s", "scenario"):
        assert key in metrics
    assert metrics["scenario"]["gains"]["lambda"] == [[2.0]]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json", "result.npz"]


def test_sim_time_is_the_time_simulated_off_the_log_grid():
    """A duration between two logged samples: sim_time_s is the duration,
    not the last sample's time."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # the loader warns about the grid
        scenario = load_scenario(PAPER, overrides={"simulation.duration": 0.255,
                                                   "simulation.log_period": 0.05})
    result = simulate(scenario)
    assert result.t[-1] == pytest.approx(0.25)
    assert result.metrics.sim_time_s == pytest.approx(0.255, abs=1e-12)


def test_metric_times_are_written_as_a_user_writes_them(tmp_path):
    """706 periods of 0.01 s end at 7.0600000000000005 in floating point: the
    metrics say 7.06."""
    result = _run(**{"simulation.duration": 7.06, "simulation.engine": "exact"})
    assert result.metrics.sim_time_s == 7.06 and result.metrics.settling_time_s is not None
    assert repr(result.metrics.settling_time_s) == f"{result.metrics.settling_time_s:.12g}"
    write_result(result, tmp_path)
    assert '"sim_time_s": 7.06,' in (tmp_path / "metrics.json").read_text()


@pytest.mark.parametrize("engine, overrides", [
    ("exact", {}), ("exact", {"communication.model": "local"}), ("exact", {"communication.delay": 0.0}),
    ("native", {}), ("diagram", {}),
])
def test_weights_of_1e300_diverge_without_a_numpy_word(engine, overrides):
    """Issue 23: the run diverges at once and says so in its status; no
    'overflow encountered' warning, no traceback (the Diagram's plant refuses
    the NaN torque: a divergence too)."""
    import warnings
    huge = [[0, 1e300, 0], [1e300, 0, 1e300], [0, 1e300, 0]]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = _run(**{"network.weights": huge, "simulation.duration": 1.0, "simulation.engine": engine,
                         **overrides})
    assert result.status == "diverged" and result.metrics.diverged_at_s <= 0.1
