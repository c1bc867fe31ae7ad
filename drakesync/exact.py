"""The exact sampled-data engine: `simulate_exact(scenario) -> Result`.

With the controller's model equal to the arm (no model error, no external
torque) inverse dynamics cancels the arm: q̈_i = v̇_des_i (7).  Each joint of
each robot is then a linear time-invariant system in the error coordinates

    s = (x, ẋ, z1, z2),   x = q_i − q_d,   ẋ = q̇_i − q̇_d,

driven by what the network delivers.  Between two communication instants
t_k = k h and t_{k+1} every delayed quantity is a held sample, so one period
is the exact update

    s_{k+1} = Φ s_k + Φ_y y_k + Γ u_k

with Φ, Φ_y, Γ from one matrix exponential per (robot, joint) block, computed
once.  y = (sin(ω t + φ), cos(ω t + φ)) is the sine trajectory's oscillator
(evaluated in closed form at t_k), u = (u_e, u_c) the held inputs:

    e2_i(t)   = b_i x_i(t) + b_i A y1(t) + u_e             (5)/(28)
    coupling  = g_i e2_i(t) + u_c                           (7)/(29)

- `paper` model (28)-(29): b = g = 0, every term is a delayed sample;
  u_e = Σ_j β_ij [q_i − q_j](t_{k−S_ij}) and
  u_c = Σ_j K_ij [e2_i − e2_j](t_{k−S_ij}) + Λ_i e2_i(t_{k−S̄_i});
  q_d cancels exactly, so y does not enter (Φ_y = 0).
- `local` model: b_i = Σ_j β_ij, g_i = Σ_j K_ij + Λ_i (the robot's own
  current signals), u_e = b_i offset − Σ_j β_ij q_j(t_{k−S_ij}),
  u_c = −Σ_j K_ij e2_j(t_{k−S_ij}).

Sampling follows SPEC.md exactly as the Diagram's `DiscreteTimeDelay`s do: the
message m_i sampled at t_k is [q_i(t_k), e2_i(t_k⁻)] (the e2 in force just
before t_k), a link of S periods delivers m(t_{k−S}) on (t_k, t_{k+1}], and
every message before t = 0 is the initial message.  Logged samples are the
values just before each instant's update, as the Diagram's loggers see them.
The update loop is a Numba kernel (a Drake discrete system costs at least one
C++ simulator step, about 2.4 us, per period: above the 1e-4 s per simulated
second target at N = 3), with cost linear in robots plus links.

With τ = 0 on every link nothing is sampled: each joint of the whole network
is one continuous linear system (x, ẋ, z1, z2 of all N robots, 4N states), and
each logging step is one dense matrix exponential; its cost grows as N².

Torques τ_i = M_i(q) q̈ + C_i(q, q̇) q̇ + g_i(q) (7) are evaluated at the
logged samples from Drake's symbolic inverse dynamics of each model file,
compiled once to NumPy code.
"""

from __future__ import annotations

import time

import numba
import numpy as np
import scipy.linalg
from pydrake.multibody.tree import JointIndex, MultibodyForces_
from pydrake.symbolic import Expression, MakeVectorVariable

from drakesync import arm
from drakesync.network import Network, laplacian
from drakesync.scenario import Scenario, ScenarioError, is_multiple
from drakesync.simulate import DIVERGENCE_RAD, Result, compute_metrics
from drakesync.trajectory import desired, trajectory_parameters

# Elements per array in one chunk of the torque evaluation (bounds memory).
_TORQUE_CHUNK = 1 << 16


def check_exact_assumptions(scenario: Scenario) -> None:
    """Raises ScenarioError (one line) where `engine: exact` would not be
    exact: model error, joint damping the controller does not model, or a
    logging period that is not a whole number of communication periods."""
    _check(scenario, Network.from_scenario(scenario))


def _check(scenario: Scenario, network: Network) -> None:
    if scenario.controller_model.mass_scale != 1.0:
        raise ScenarioError(
            "simulation.engine: exact needs the controller's model equal to the arm"
            f" (controller_model.mass_scale is {scenario.controller_model.mass_scale});"
            " use engine: diagram to study model error")
    sim, h = scenario.simulation, network.period
    if not network.direct and not is_multiple(sim.log_period, h):
        raise ScenarioError(
            f"simulation.log_period: engine exact logs at the communication instants;"
            f" {sim.log_period} s is not a whole number of periods h = {h} s")
    for index in _robots_by_model(scenario).values():
        plant, _ = arm.make_controller_model(scenario=scenario, robot_index=index[0])
        for k in range(plant.num_joints()):
            joint = plant.get_joint(JointIndex(k))
            if np.any(joint.default_damping_vector() != 0):
                raise ScenarioError(
                    f"robots[{index[0]}].model: joint '{joint.name()}' has damping, which the"
                    " controller's inverse dynamics does not cancel; use engine: diagram")


def simulate_exact(scenario: Scenario) -> Result:
    """Runs `scenario` on the exact engine; the same Result, metrics and
    status as `simulate` on the Diagram (`engine: exact` in the metrics).

    `build_time_s` covers the checks, the matrix exponentials, the kernel
    (Numba, cached on disk) and the torque functions; `wall_time_s` advancing
    the simulation; `output_time_s` the torques at the logged samples.
    """
    start = time.perf_counter()
    network = Network.from_scenario(scenario)
    _check(scenario, network)
    torque = _TorqueModel(scenario)
    if network.direct:
        run = _DirectRun(scenario, network)
    else:
        run = _SampledRun(scenario, network)
    build_time = time.perf_counter() - start

    start = time.perf_counter()
    t, q, v, e2, qdd, diverged_at = run.advance()
    wall_time = time.perf_counter() - start

    start = time.perf_counter()
    tau = torque(q, v, qdd)
    output_time = time.perf_counter() - start

    q_d = desired(scenario, t)[0]
    metrics = compute_metrics(t=t, q=q, q_d=q_d, diverged_at=diverged_at)
    metrics["wall_time_s"] = wall_time
    metrics["build_time_s"] = build_time
    metrics["output_time_s"] = output_time
    metrics["engine"] = "exact"
    return Result(scenario=scenario, t=t, q=q, v=v, e2=e2, tau=tau, q_d=q_d,
                  metrics=metrics)


def _robots_by_model(scenario: Scenario) -> dict[str, list[int]]:
    """Robot indices grouped by the arm model file they load."""
    groups: dict[str, list[int]] = {}
    for i in range(scenario.n_robots):
        groups.setdefault(str(arm.arm_model_file(scenario, i).resolve()), []).append(i)
    return groups


def _n_samples(scenario: Scenario, period: float) -> int:
    """Logged samples at 0, period, 2 period, ... ≤ duration (as the
    Diagram's periodic loggers)."""
    return int(np.floor(scenario.simulation.duration / period + 1e-9)) + 1


# --- the sampled network ---------------------------------------------------


class _SampledRun:
    """The per-(robot, joint) exact period update and the kernel's arrays.

    Block shapes (N robots, n joints): phi (N, n, 4, 4), phi_y (N, n, 4, 2),
    gamma (N, n, 4, 2); acc (N, n, 8) the row of ẍ over (s, y, u);
    e2_coef (N, n, 2): e2 = e2_coef[0] x + e2_coef[1] y1 + u_e.
    """

    def __init__(self, scenario: Scenario, network: Network):
        N, n, h = network.n_robots, network.n_joints, network.period
        self._scenario = scenario
        self._network = network
        self._local = network.model == "local"
        p = trajectory_parameters(scenario)
        self._traj = np.stack([p["offset"], p["amplitude"], p["frequency"], p["phase"]])

        links = network.links  # sorted by (receiver, sender)
        self._ptr = np.searchsorted([link.receiver for link in links], np.arange(N + 1))
        self._sender = np.array([link.sender for link in links], dtype=np.int64)
        self._steps = np.array([link.steps for link in links], dtype=np.int64)
        self._beta = np.array([network.beta[link.receiver, link.sender] for link in links])
        self._weight = np.array([network.K[link.receiver, link.sender] for link in links])
        self._max_steps = np.array([network.own_history_steps(i)[-1] for i in range(N)],
                                   dtype=np.int64)
        beta_sum = np.bincount([link.receiver for link in links], self._beta, minlength=N)
        weight_sum = np.bincount([link.receiver for link in links], self._weight, minlength=N)

        kp, kd, lam = network.kp, network.kd, network.lam
        amp, omega = p["amplitude"], p["frequency"]
        if self._local:
            b = np.broadcast_to(beta_sum[:, None], (N, n))
            g = weight_sum[:, None] + lam                        # Σ_j K_ij + Λ_i (local 29)
        else:
            b = g = np.zeros((N, n))
        self._bsum_offset = beta_sum[:, None] * p["offset"] if self._local else np.zeros((N, n))
        # ẍ = −Kp e − Kd ė − Λ ẋ + coupling, e = x + Λ z1 + z2, ė = ẋ + Λ x + e2   (4)-(7)
        M = np.zeros((N, n, 8, 8))
        M[..., 0, 1] = 1.0
        M[..., 1, 0] = -kp - kd * lam + (g - kd) * b
        M[..., 1, 1] = -kd - lam
        M[..., 1, 2] = -kp * lam
        M[..., 1, 3] = -kp
        M[..., 1, 4] = (g - kd) * b * amp
        M[..., 1, 6] = g - kd
        M[..., 1, 7] = 1.0
        M[..., 2, 0] = 1.0                                        # ż1 = x
        M[..., 3, 0] = b                                          # ż2 = e2
        M[..., 3, 4] = b * amp
        M[..., 3, 6] = 1.0
        M[..., 4, 5] = omega                                      # ẏ1 = ω y2
        M[..., 5, 4] = -omega                                     # ẏ2 = −ω y1
        self._acc = np.ascontiguousarray(M[..., 1, :])
        E = scipy.linalg.expm(M * h)
        self._phi = np.ascontiguousarray(E[..., :4, :4])
        self._phi_y = np.ascontiguousarray(E[..., :4, 4:6])
        self._gamma = np.ascontiguousarray(E[..., :4, 6:8])
        self._e2_coef = np.ascontiguousarray(np.stack([b, b * amp], axis=-1))

        sim = scenario.simulation
        self._log_every = int(round(sim.log_period / h))
        self._n_steps = int(np.floor(sim.duration / h + 1e-9))
        self._n_logs = self._n_steps // self._log_every + 1
        _sampled_kernel_compiled()

    def advance(self):
        """Runs the kernel: (t, q, v, e2, q̈, diverged_at), arrays (T, N, n)."""
        net, scenario = self._network, self._scenario
        N, n, h = net.n_robots, net.n_joints, net.period
        q_d, qd_dot, _ = desired(scenario, np.zeros(1))
        s = np.zeros((N, n, 4))
        s[..., 0] = net.q0 - q_d[0]
        s[..., 1] = net.v0 - qd_dot[0]
        depth = int(self._steps.max()) + 1
        m0 = net.initial_messages()                                  # (N, 2n)
        q_hist = np.ascontiguousarray(np.broadcast_to(m0[:, :n], (depth, N, n)))
        e2_hist = np.ascontiguousarray(np.broadcast_to(m0[:, n:], (depth, N, n)))
        logs = np.empty((4, self._n_logs, N, n))
        n_logged, diverged_step = _run_sampled(
            self._phi, self._phi_y, self._gamma, self._acc, self._e2_coef,
            self._ptr, self._sender, self._steps, self._beta, self._weight,
            self._max_steps, net.lam, self._local, self._bsum_offset, self._traj,
            _oscillator(scenario, np.arange(self._n_steps + 1) * h), self._n_steps, self._log_every, s, q_hist, e2_hist, logs, DIVERGENCE_RAD)
        t = np.arange(n_logged) * self._log_every * h
        diverged_at = None if diverged_step < 0 else diverged_step * h
        q, v, e2, qdd = (a[:n_logged] for a in logs)
        return t, q, v, e2, qdd, diverged_at


def _oscillator(scenario: Scenario, t: np.ndarray) -> np.ndarray:
    """y = (sin, cos)(ω t + φ) of the trajectory's sine, (T, n, 2)."""
    p = trajectory_parameters(scenario)
    angle = np.outer(t, p["frequency"]) + p["phase"]
    return np.stack([np.sin(angle), np.cos(angle)], axis=-1)


@numba.njit(cache=True)
def _sampled_inputs(k, ptr, sender, steps, beta, weight, max_steps, lam, local,
                    bsum_offset, q_hist, e2_hist, u):
    """The held inputs u (N, n, 2) = (u_e, u_c) of period (t_k, t_{k+1}]
    from the message history (slot m mod depth holds the message of t_m)."""
    depth = q_hist.shape[0]
    N, n = lam.shape
    for i in range(N):
        for j in range(n):
            u[i, j, 0] = bsum_offset[i, j]
            u[i, j, 1] = 0.0
        for link in range(ptr[i], ptr[i + 1]):
            src = sender[link]
            slot = (k - steps[link]) % depth
            for j in range(n):
                if local:
                    u[i, j, 0] -= beta[link] * q_hist[slot, src, j]           # local (28)
                    u[i, j, 1] -= weight[link] * e2_hist[slot, src, j]        # local (29)
                else:
                    u[i, j, 0] += beta[link] * (q_hist[slot, i, j] - q_hist[slot, src, j])  # (28)
                    u[i, j, 1] += weight[link] * (e2_hist[slot, i, j] - e2_hist[slot, src, j])  # (29)
        if not local:
            slot = (k - max_steps[i]) % depth
            for j in range(n):
                u[i, j, 1] += lam[i, j] * e2_hist[slot, i, j]                 # Λ_i e2_i(t − τ̄_i) (29)


@numba.njit(cache=True)
def _run_sampled(phi, phi_y, gamma, acc, e2_coef, ptr, sender, steps, beta, weight,
                 max_steps, lam, local, bsum_offset, traj, oscillator, n_steps, log_every,
                 s, q_hist, e2_hist, logs, divergence):
    """Advances the sampled network n_steps periods from t = 0.

    s (N, n, 4) the error state, updated in place; q_hist, e2_hist
    (depth, N, n) the message ring, filled with the initial messages; traj
    (4, n) offset, amplitude, ω, φ; logs (4, T, N, n) receives q, q̇, e2, q̈ at
    every log_every-th instant; oscillator (n_steps + 1, n, 2) the
    trajectory's y = (sin, cos)(ω t_k + φ).  Returns (samples logged, step
    at which a joint passed `divergence` or −1).
    """
    depth = q_hist.shape[0]
    N, n = lam.shape
    u = np.empty((N, n, 2))
    s_next = np.empty(4)
    # Before t = 0 every delay line outputs the initial message.
    _sampled_inputs(-1, ptr, sender, steps, beta, weight, max_steps, lam, local,
                    bsum_offset, q_hist, e2_hist, u)
    logged = 0
    for k in range(n_steps + 1):
        y = oscillator[k]
        slot = k % depth
        log = k % log_every == 0
        diverged = False
        for i in range(N):
            for j in range(n):
                amp, omega = traj[1, j], traj[2, j]
                q = s[i, j, 0] + traj[0, j] + amp * y[j, 0]
                e2 = e2_coef[i, j, 0] * s[i, j, 0] + e2_coef[i, j, 1] * y[j, 0] + u[i, j, 0]
                q_hist[slot, i, j] = q              # message m_i = [q_i(t_k), e2_i(t_k⁻)]
                e2_hist[slot, i, j] = e2
                if not abs(q) <= divergence:
                    diverged = True
                if log:
                    logs[0, logged, i, j] = q
                    logs[1, logged, i, j] = s[i, j, 1] + amp * omega * y[j, 1]
                    logs[2, logged, i, j] = e2
                    qdd = -amp * omega * omega * y[j, 0]             # q̈ = q̈_d + ẍ
                    for c in range(4):
                        qdd += acc[i, j, c] * s[i, j, c]
                    for c in range(2):
                        qdd += acc[i, j, 4 + c] * y[j, c] + acc[i, j, 6 + c] * u[i, j, c]
                    logs[3, logged, i, j] = qdd
        if log:
            logged += 1
        if diverged:
            return logged, k
        if k == n_steps:
            break
        _sampled_inputs(k, ptr, sender, steps, beta, weight, max_steps, lam, local,
                        bsum_offset, q_hist, e2_hist, u)
        for i in range(N):
            for j in range(n):
                for r in range(4):
                    s_next[r] = (phi[i, j, r, 0] * s[i, j, 0] + phi[i, j, r, 1] * s[i, j, 1]
                                 + phi[i, j, r, 2] * s[i, j, 2] + phi[i, j, r, 3] * s[i, j, 3]
                                 + phi_y[i, j, r, 0] * y[j, 0] + phi_y[i, j, r, 1] * y[j, 1]
                                 + gamma[i, j, r, 0] * u[i, j, 0] + gamma[i, j, r, 1] * u[i, j, 1])
                for r in range(4):
                    s[i, j, r] = s_next[r]
    return logged, -1


def _sampled_kernel_compiled() -> None:
    """Compiles (or loads from Numba's cache) the kernel on a tiny network,
    so that compilation counts as build time, never as run time."""
    N, n = 1, 1
    z = np.zeros
    _run_sampled(z((N, n, 4, 4)), z((N, n, 4, 2)), z((N, n, 4, 2)), z((N, n, 8)),
                 z((N, n, 2)), np.zeros(N + 1, np.int64), z(0, np.int64), z(0, np.int64),
                 z(0), z(0), z(N, np.int64), z((N, n)), False, z((N, n)), z((4, n)),
                 z((1, n, 2)), 0, 1, z((N, n, 4)), z((1, N, n)), z((1, N, n)),
                 z((4, 1, N, n)), 1e3)


# --- the directly wired network (τ = 0) ------------------------------------


class _DirectRun:
    """τ = 0: per joint, the 4N-state linear system of the whole network,
    X = (x, ẋ, z1, z2) of every robot, stepped by Φ = expm(A δ) per logging
    step δ."""

    def __init__(self, scenario: Scenario, network: Network):
        N, n = network.n_robots, network.n_joints
        self._scenario, self._network = scenario, network
        self._delta = scenario.simulation.log_period
        self._n_logs = _n_samples(scenario, self._delta)
        L_beta, L_K = laplacian(network.beta), laplacian(network.K)
        eye, zero = np.eye(N), np.zeros((N, N))
        self._A = np.empty((n, 4 * N, 4 * N))
        self._e2 = np.empty((n, N, 4 * N))                  # e2 = Lβ x  (5)
        for j in range(n):
            kp, kd, lam = (np.diag(g[:, j]) for g in (network.kp, network.kd, network.lam))
            # ẍ = −Kp (x + Λ z1 + z2) − Kd (ẋ + Λ x + e2) − Λ ẋ + L_K e2 + Λ e2   (7)
            acc = [-kp - kd @ lam + (L_K + lam - kd) @ L_beta, -kd - lam, -kp @ lam, -kp]
            self._A[j] = np.block([[zero, eye, zero, zero], acc,
                                   [eye, zero, zero, zero], [L_beta, zero, zero, zero]])
            self._e2[j] = np.hstack([L_beta, zero, zero, zero])
        self._phi = scipy.linalg.expm(self._A * self._delta)

    def advance(self):
        """(t, q, v, e2, q̈, diverged_at), arrays (T, N, n)."""
        net, scenario = self._network, self._scenario
        N, n, T = net.n_robots, net.n_joints, self._n_logs
        q_d0, qd_dot0, _ = desired(scenario, np.zeros(1))
        X = np.empty((T, n, 4 * N))
        X[0] = np.hstack([(net.q0 - q_d0[0]).T, (net.v0 - qd_dot0[0]).T,
                          np.zeros((n, 2 * N))])
        with np.errstate(over="ignore", invalid="ignore"):
            for k in range(1, T):
                X[k] = np.matmul(self._phi, X[k - 1][:, :, None])[:, :, 0]
        t = np.arange(T) * self._delta
        q_d, qd_dot, qd_ddot = desired(scenario, t)
        q = X[:, :, :N].transpose(0, 2, 1) + q_d[:, None, :]
        bad = ~(np.abs(q) <= DIVERGENCE_RAD).all(axis=(1, 2))
        diverged_at = None
        if bad.any():
            last = int(np.argmax(bad))
            diverged_at = float(t[last])
            X, t, q, qd_dot, qd_ddot = X[:last + 1], t[:last + 1], q[:last + 1], \
                qd_dot[:last + 1], qd_ddot[:last + 1]
        v = X[:, :, N:2 * N].transpose(0, 2, 1) + qd_dot[:, None, :]
        e2 = np.einsum("jrs,tjs->trj", self._e2, X)
        qdd = np.einsum("jrs,tjs->trj", self._A[:, N:2 * N, :], X) + qd_ddot[:, None, :]
        return t, q, v, e2, qdd, diverged_at


# --- torques at the logged samples -----------------------------------------


class _TorqueModel:
    """τ = M(q) q̈ + C(q, q̇) q̇ − τ_g(q) of each robot's arm (7), as NumPy
    code generated from Drake's symbolic inverse dynamics, one function per
    model file."""

    def __init__(self, scenario: Scenario):
        self._groups = []
        n = scenario.n_joints
        for index in _robots_by_model(scenario).values():
            plant, _ = arm.make_controller_model(scenario=scenario, robot_index=index[0])
            symbolic = plant.ToSymbolic()
            context = symbolic.CreateDefaultContext()
            q, v, a = (MakeVectorVariable(n, name) for name in ("q", "v", "a"))
            symbolic.SetPositions(context, q)
            symbolic.SetVelocities(context, v)
            forces = MultibodyForces_[Expression](symbolic)
            symbolic.CalcForceElementsContribution(context, forces)
            tau = symbolic.CalcInverseDynamics(context, a, forces)
            self._groups.append((np.array(index), _numpy_function(
                list(tau), [*q, *v, *a], where=f"robots[{index[0]}].model")))

    def __call__(self, q: np.ndarray, v: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """τ (T, N, n) N·m at samples q, q̇, q̈ (T, N, n)."""
        T, N, n = q.shape
        tau = np.empty_like(q)
        for robots, function in self._groups:
            rows = max(1, _TORQUE_CHUNK // len(robots))
            for start in range(0, T, rows):
                chunk = slice(start, start + rows)
                args = [x[chunk][:, robots, j] for x in (q, v, qdd) for j in range(n)]
                for j, value in enumerate(function(*args)):
                    tau[chunk, robots, j] = value
        return tau


_NUMPY_NAMES = {
    "sin": "sin", "cos": "cos", "tan": "tan", "asin": "arcsin", "acos": "arccos",
    "atan": "arctan", "atan2": "arctan2", "sinh": "sinh", "cosh": "cosh",
    "tanh": "tanh", "exp": "exp", "log": "log", "sqrt": "sqrt", "abs": "abs",
    "pow": "power", "min": "minimum", "max": "maximum",
}


def _numpy_function(expressions: list, variables: list, *, where: str):
    """Compiles Drake symbolic `expressions` of `variables` into a NumPy
    function f(*arrays) -> list of arrays (one per expression), sharing
    repeated subexpressions."""
    names = {var.get_id(): f"x{k}" for k, var in enumerate(variables)}
    lines: list[str] = []
    seen: dict[str, str] = {}

    def emit(expression) -> str:
        if not isinstance(expression, Expression):
            return repr(float(expression))
        key = expression.to_string()
        if key in seen:
            return seen[key]
        function, args = expression.Unapply()
        if function is Expression:
            (arg,) = args
            code = repr(float(arg)) if isinstance(arg, (int, float)) else names[arg.get_id()]
            seen[key] = code
            return code
        parts = [emit(arg) for arg in args]
        name = function.__name__
        if name == "_reduce_add":
            code = " + ".join(parts)
        elif name == "_reduce_mul":
            code = " * ".join(parts)
        elif name == "truediv":
            code = f"{parts[0]} / {parts[1]}"
        elif name in _NUMPY_NAMES:
            code = f"np.{_NUMPY_NAMES[name]}({', '.join(parts)})"
        else:
            raise ScenarioError(f"{where}: engine exact cannot evaluate '{name}' in the"
                                " arm's inverse dynamics; use engine: diagram")
        seen[key] = f"t{len(lines)}"
        lines.append(f"    t{len(lines)} = {code}")
        return seen[key]

    results = [emit(expression) for expression in expressions]
    source = (f"def f({', '.join(names.values())}):\n" + "\n".join(lines)
              + f"\n    return [{', '.join(results)}]\n")
    scope = {"np": np}
    exec(compile(source, "<inverse dynamics>", "exec"), scope)
    return scope["f"]
