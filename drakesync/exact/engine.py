"""The exact engine's run: checks, the per-period matrix exponentials of the
sampled network and the matrix exponentials of the directly wired one (the
package docstring gives the equations)."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
import scipy.linalg

from drakesync import timegrid
from drakesync.engines.base import Engine
from drakesync.exact.draws import draw_held
from drakesync.exact.kernel import compile_kernel, run_sampled, run_seeds
from drakesync.exact.torque import TorqueModel
from drakesync.network import laplacian
from drakesync.plan import Plan
from drakesync.results import (
    DIVERGENCE_RAD,
    Metrics,
    Result,
    compute_metrics,
    make_result,
    metrics_from_errors,
)
from drakesync.scenario import DelayModel
from drakesync.scenario import Engine as EngineName
from drakesync.schedule import ring_depth
from drakesync.trajectory import desired, trajectory_parameters

# Periods advanced by one call of the kernel at most: Python handles a
# pending signal (Ctrl-C, SIGTERM) between two (about 0.05 s at N = 3).
CHUNK_PERIODS = 50_000


class ExactEngine(Engine):
    """The exact sampled-data engine (the package docstring gives the
    equations): the same Result, metrics and status as the Diagram
    (`engine: exact` in the metrics).

    `build_time_s` covers the matrix exponentials, the kernel (Numba,
    cached on disk) and the torque functions; `wall_time_s` advancing the
    simulation; `output_time_s` the torques at the logged samples.
    """

    name = EngineName.EXACT

    def check(self, plan: Plan) -> list[str]:
        """Where the engine would not be exact: model error, joint damping
        the controller does not model, or a logging period that is not a
        whole number of communication periods; and a joint its torques'
        recursive dynamics does not take (neither revolute nor fixed)."""
        scenario, where = plan.scenario, plan.where
        reasons = []
        if scenario.controller_model.mass_scale != 1.0:
            reasons.append(
                f"{where}: simulation.engine: exact needs the controller's model equal to the arm"
                f" (controller_model.mass_scale is {scenario.controller_model.mass_scale});"
                " use engine: diagram to study model error")
        if not plan.network.direct and plan.grid.log_every is None:
            reasons.append(
                f"{where}: simulation.log_period: engine exact logs at the communication instants;"
                f" {scenario.simulation.log_period} s is not a whole number of periods"
                f" h = {plan.grid.period} s")
        for model in plan.arms:
            joint = model.damped_joint()
            if joint is not None:
                reasons.append(
                    f"{where}: robots[{model.robots[0]}].model: joint '{joint}' has damping, which the"
                    " controller's inverse dynamics does not cancel; use engine: diagram")
        return reasons + plan.unsupported_joints(engine=self.name)

    def _run(self, plan: Plan) -> Result:
        # A network that blows up (weights of 1e300) overflows in its
        # matrices and torques: the run says so (status diverged), not NumPy.
        with np.errstate(over="ignore", invalid="ignore"):
            start = time.perf_counter()
            torque = TorqueModel(plan)
            run = _DirectRun(plan) if plan.network.direct else _SampledRun(plan)
            build_time = time.perf_counter() - start

            start = time.perf_counter()
            t, q, v, e2, qdd, diverged_at = run.advance()
            wall_time = time.perf_counter() - start

            start = time.perf_counter()
            tau = torque(q, v, qdd)
            output_time = time.perf_counter() - start

        q_d = desired(plan.scenario, t)[0]
        metrics = compute_metrics(t=t, q=q, q_d=q_d, diverged_at=diverged_at, engine=self.name)
        metrics.wall_time_s, metrics.build_time_s, metrics.output_time_s = wall_time, build_time, output_time
        return make_result(scenario=plan.scenario, metrics=metrics, t=t, q_d=q_d,
                           signals={"q": q, "v": v, "e2": e2, "tau": tau}, schedule=plan.schedule)


    def run_seeds(self, plan: Plan, seeds: Sequence[int]) -> list[Metrics]:
        """The metrics of the plan's scenario with `communication.seed` set
        to each of `seeds`: `run_held` on their schedules, drawn in one call
        (`draw_held`).  The plan's schedule must be drawn (`batches`)."""
        if not self.batches(plan):
            raise ValueError(f"{plan.where}: run_seeds needs a schedule drawn from the seed")
        start = time.perf_counter()
        held = draw_held(plan, np.asarray(seeds, dtype=np.uint64))
        return self.run_held(plan, held, draw_time=time.perf_counter() - start)

    def run_held(self, plan: Plan, held: np.ndarray, *, draw_time: float = 0.0) -> list[Metrics]:
        """The metrics of the plan run under each arrival schedule of held
        (B, n_periods, L), in one call of the kernel (the matrices built
        once, no torques): each equal to `run`'s under that schedule.
        `build_time_s` (with `draw_time`, s) and `wall_time_s` are the
        batch's shares per run."""
        self.require(plan)
        start = time.perf_counter()
        run = _SampledRun(plan)
        build_time = time.perf_counter() - start + draw_time
        start = time.perf_counter()
        curves = run.advance_seeds(held)
        wall_time = time.perf_counter() - start
        metrics = []
        for t, track, sync, diverged_at in curves:
            m = metrics_from_errors(t=t, track=track, sync=sync, diverged_at=diverged_at, engine=self.name)
            m.wall_time_s, m.build_time_s = wall_time / len(curves), build_time / len(curves)
            metrics.append(m)
        return metrics

    @staticmethod
    def batches(plan: Plan) -> bool:
        """Whether `run_seeds` runs the plan: a sampled network whose
        schedule is drawn from `communication.seed` (not replayed)."""
        return plan.network.scheduled and plan.scenario.communication.schedule is None


EXACT = ExactEngine()


# --- the sampled network ---------------------------------------------------


class _SampledRun:
    """The per-(robot, joint) exact period update and the kernel's arrays.

    Block shapes (N robots, n joints): phi (N, n, 4, 4), phi_y (N, n, 4, 2),
    gamma (N, n, 4, 2); acc (N, n, 8) the row of ẍ over (s, y, u);
    e2_coef (N, n, 2): e2 = e2_coef[0] x + e2_coef[1] y1 + u_e.
    """

    def __init__(self, plan: Plan):
        network = plan.network
        N, n, h = network.n_robots, network.n_joints, network.period
        self._plan = plan
        self._local = network.model == DelayModel.LOCAL
        p = trajectory_parameters(plan.scenario)
        self._traj = np.stack([p["offset"], p["amplitude"], p["frequency"], p["phase"]])

        table = network.table
        beta_sum = np.bincount(table.receiver, table.beta, minlength=N)
        weight_sum = np.bincount(table.receiver, table.weight, minlength=N)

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

        self._log_every = plan.grid.log_every
        self._n_steps = plan.grid.n_steps
        self._n_logs = self._n_steps // self._log_every + 1
        compile_kernel()

    def _initial(self):
        """The error state s (N, n, 4) at t = 0 and the initial messages
        m0 (N, 2n)."""
        net = self._plan.network
        q_d, qd_dot, _ = desired(self._plan.scenario, np.zeros(1))
        s = np.zeros((net.n_robots, net.n_joints, 4))
        s[..., 0] = net.q0 - q_d[0]
        s[..., 1] = net.v0 - qd_dot[0]
        return s, net.initial_messages()

    def _arguments(self, *, k_start: int = 0, k_stop: int | None = None):
        """The kernel's arguments before and after `held`, shared by every
        run of the plan, for periods k_start ≤ k < k_stop (default: all)."""
        plan = self._plan
        net, table = plan.network, plan.network.table
        k_stop = self._n_steps + 1 if k_stop is None else k_stop
        oscillator = _oscillator(plan.scenario, np.arange(k_start, k_stop) * net.period)
        head = (self._phi, self._phi_y, self._gamma, self._acc, self._e2_coef,
                table.ptr, table.sender, table.steps)
        tail = (table.beta, table.weight, table.longest, net.lam, self._local, self._bsum_offset,
                self._traj, oscillator, self._n_steps, self._log_every)
        return head, tail

    def advance(self):
        """Runs the kernel: (t, q, v, e2, q̈, diverged_at), arrays (T, N, n)."""
        net, held = self._plan.network, self._plan.held
        N, n, h = net.n_robots, net.n_joints, net.period
        s, m0 = self._initial()
        depth = max(net.table.max_steps + 1, ring_depth(held))
        q_hist = np.ascontiguousarray(np.broadcast_to(m0[:, :n], (depth, N, n)))
        e2_hist = np.ascontiguousarray(np.broadcast_to(m0[:, n:], (depth, N, n)))
        logs = np.empty((4, self._n_logs, N, n))
        u = np.empty((N, n, 2))
        n_logged, diverged_step = 0, -1
        # In calls of CHUNK_PERIODS periods: Python handles a signal between
        # two, and the trajectory's samples are made per call.
        for k_start in range(0, self._n_steps + 1, CHUNK_PERIODS):
            k_stop = min(k_start + CHUNK_PERIODS, self._n_steps + 1)
            head, tail = self._arguments(k_start=k_start, k_stop=k_stop)
            n_logged, diverged_step = run_sampled(
                *head, held, *tail, s, q_hist, e2_hist, logs, DIVERGENCE_RAD,
                u, k_start, k_stop, n_logged)
            if diverged_step >= 0:
                break
        t = np.arange(n_logged) * self._log_every * h
        diverged_at = None if diverged_step < 0 else diverged_step * h
        q, v, e2, qdd = (a[:n_logged] for a in logs)
        return t, q, v, e2, qdd, diverged_at

    def advance_seeds(self, held: np.ndarray) -> list[tuple]:
        """Runs the kernel once per schedule of held (B, n_periods, L):
        per run (t (T,) s, tracking error (T,) rad, sync error (T,) rad,
        diverged_at s or None), each equal to `advance`'s under that
        schedule."""
        plan = self._plan
        h, B, T = plan.network.period, held.shape[0], self._n_logs
        s0, m0 = self._initial()
        depth = max(plan.network.table.max_steps + 1, ring_depth(held.transpose(1, 0, 2)))
        t = np.arange(T) * self._log_every * h
        q_d = desired(plan.scenario, t)[0]
        track, sync = np.empty((B, T)), np.empty((B, T))
        n_logged, diverged = np.empty(B, dtype=np.int64), np.empty(B, dtype=np.int64)
        head, tail = self._arguments()
        run_seeds(*head, held, *tail, s0, m0, depth, q_d, DIVERGENCE_RAD, track, sync, n_logged, diverged)
        return [(t[:c], track[b, :c], sync[b, :c], None if diverged[b] < 0 else int(diverged[b]) * h)
                for b, c in enumerate(n_logged.tolist())]


def _oscillator(scenario, t: np.ndarray) -> np.ndarray:
    """y = (sin, cos)(ω t + φ) of the trajectory's sine, (T, n, 2)."""
    p = trajectory_parameters(scenario)
    angle = np.outer(t, p["frequency"]) + p["phase"]
    return np.stack([np.sin(angle), np.cos(angle)], axis=-1)


# --- the directly wired network (τ = 0) ------------------------------------


class _DirectRun:
    """τ = 0: per joint, the 4N-state linear system of the whole network,
    X = (x, ẋ, z1, z2) of every robot, stepped by Φ = expm(A δ) per logging
    step δ."""

    def __init__(self, plan: Plan):
        network = plan.network
        N, n = network.n_robots, network.n_joints
        self._plan = plan
        self._delta = plan.grid.log_period
        self._n_logs = timegrid.instants(plan.grid.duration, self._delta)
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
        net, scenario = self._plan.network, self._plan.scenario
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
