"""Torques at the exact engine's logged samples: τ = M(q) q̈ + C(q, q̇) q̇ −
τ_g(q) (7) of each arm model, by the recursive Newton-Euler algorithm that
the native engine's C is traced from (`drakesync.dynamics`), run on
NumPy arrays of samples."""

from __future__ import annotations

import numpy as np

from drakesync import dynamics
from drakesync.plan import Plan
from drakesync.scenario import Engine

# Elements per array in one chunk of the torque evaluation (bounds memory).
_TORQUE_CHUNK = 1 << 16


class TorqueModel:
    """τ = M(q) q̈ + C(q, q̇) q̇ − τ_g(q) of each robot's arm (7): the numeric
    tables of each model file's controller model (`dynamics.arm_tables`)."""

    def __init__(self, plan: Plan):
        self._groups = [
            (np.array(model.robots), dynamics.arm_tables(
                model.plant, context=model.context, engine=Engine.EXACT,
                where=f"{plan.where}: robots[{model.robots[0]}].model"))
            for model in plan.arms]

    def __call__(self, q: np.ndarray, v: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """τ (T, N, n) N·m at samples q, q̇, q̈ (T, N, n)."""
        T, N, n = q.shape
        tau = np.empty_like(q)
        for robots, tables in self._groups:
            rows = max(1, _TORQUE_CHUNK // len(robots))
            for start in range(0, T, rows):
                chunk = slice(start, start + rows)
                args = [[x[chunk][:, robots, j] for j in range(n)] for x in (q, v, qdd)]
                for j, value in enumerate(dynamics.torques(tables, *args)):
                    tau[chunk, robots, j] = value
        return tau
