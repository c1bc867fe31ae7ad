"""The native engine's Python side: generating, building and running the C
closed loop of a plan (`NATIVE.run(plan) -> Result`).

`program(plan)` assembles the C source (one generated function per
distinct arm model, then `core.c`) and compiles it (cached); `Simulation`
holds one `ds_sim` of the C core (create, step_to, outputs, state copy in
and out), which is what an FMU drives; `simulate_native` runs a scenario to
its logging instants in C calls of at most CHUNK_PERIODS periods (a
signal, Ctrl-C or SIGTERM, is handled between two).
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from drakesync import dynamics, timegrid
from drakesync.engines.base import Engine
from drakesync.errors import RunRefused
from drakesync.native import build, codegen
from drakesync.plan import Plan, as_plan
from drakesync.results import DIVERGENCE_RAD, SIGNALS, Metrics, Result, compute_metrics, make_result
from drakesync.scenario import DelayModel, Scenario
from drakesync.scenario import Engine as EngineName
from drakesync.trajectory import desired, trajectory_parameters

CORE = Path(__file__).with_name("core.c")          # the closed loop
DRIVER = Path(__file__).with_name("driver.c")      # its interface, after it in one unit
METHODS = {"rk4": 0, "dopri5": 1, "rk6": 2}
# The default integrator: Butcher's sixth-order Runge-Kutta method (7
# derivatives a step), DEFAULT_SUBSTEPS steps per communication period: on
# the paper scenario over 30 s, 9e-9 rad from the Diagram at RK5 accuracy
# 1e-10, 5e-8 with model error (mass scale 1.3); RK4 needs 4 steps (16
# derivatives) for as much (docs/native.md).
DEFAULT_METHOD = "rk6"
DEFAULT_SUBSTEPS = 1
# Periods advanced by one C call of a run at most: Python handles a pending
# signal between two (about 0.01-0.3 s of wall time at N = 3-100).
CHUNK_PERIODS = 20_000

_int_p = ctypes.POINTER(ctypes.c_int)
_dbl_p = ctypes.POINTER(ctypes.c_double)


class Tables(ctypes.Structure):
    """`ds_tables` of core.c (the network as run-time data)."""

    _fields_ = [("n_robots", ctypes.c_int), ("n_links", ctypes.c_int), ("depth", ctypes.c_int),
                ("substeps", ctypes.c_int), ("method", ctypes.c_int), ("local", ctypes.c_int),
                ("direct", ctypes.c_int), ("cancel", ctypes.c_int), ("h", ctypes.c_double),
                ("divergence", ctypes.c_double),
                ("model", _int_p), ("scale", _dbl_p), ("kp", _dbl_p), ("kd", _dbl_p),
                ("lam", _dbl_p), ("ptr", _int_p), ("sender", _int_p), ("steps", _int_p),
                ("beta", _dbl_p), ("weight", _dbl_p), ("own_max", _int_p), ("traj", _dbl_p),
                ("q0", _dbl_p), ("v0", _dbl_p), ("m0", _dbl_p),
                ("n_periods", ctypes.c_int), ("held", _int_p)]


@dataclasses.dataclass
class Program:
    """A scenario's C source, compiled: `models` the model file of each arm
    model index, `robot_model` (N,) the index of each robot's arm."""

    source: str
    library: ctypes.CDLL
    path: Path
    models: list[Path]
    robot_model: np.ndarray
    generate_s: float
    compile_s: float
    cache_hit: bool

    @property
    def build_s(self) -> float:
        return self.generate_s + self.compile_s


ARM_TERMS = codegen.ARM_TERMS


def core_source(n: int) -> str:
    """The fixed core (core.c) for NJ = n as a translation unit of its own:
    one object for every scenario of n-joint arms."""
    return (f"#include <math.h>\n\n#define NJ {n}\n\n{codegen.LANES}\n{ARM_TERMS};\n\n" + CORE.read_text()
            + "\n" + DRIVER.read_text())


# Each model's traced terms by its name (`codegen.function_name`: the hash
# of the model's tables and of the code that traces them), kept for the
# process: a sweep worker's points, or an FMU export after a run, trace each
# model once (a 7-joint arm takes 0.03-0.1 s), and each set of frames once.
_TRACED: dict[str, codegen.Traced] = {}


def _arm_function(plant, model_file: Path) -> tuple[str, codegen.Traced]:
    """(C name, traced terms) of one model (`codegen.trace_model`), traced
    once per process; a model of the frames of one traced before (the same
    arm, another payload) takes its function with its own numbers."""
    tables = dynamics.arm_tables(plant, where=model_file.name, engine=EngineName.NATIVE)
    name = codegen.function_name(tables)
    if name not in _TRACED:
        frames = codegen.frames_digest(tables)
        like = next((traced for traced in _TRACED.values() if traced.frames == frames), None)
        _TRACED[name] = codegen.trace_model(tables, like=like)
    return name, _TRACED[name]


def model_source(run: Plan | Scenario) -> tuple[str, list[Path], np.ndarray]:
    """(C source of the arms' terms and `arm_terms`, model files, (N,) model
    index of each robot): the part generated from the plan's arm models."""
    plan = as_plan(run)
    models, files = {}, []
    robot_model = np.zeros(plan.network.n_robots, dtype=np.int32)
    for model in plan.arms:
        name, traced = _arm_function(model.plant, model.file)
        if name not in models:
            models[name] = traced
            files.append(model.file)
        robot_model[list(model.robots)] = list(models).index(name)
    header = ("/* Generated by drakesync.native from the arm models' recursive dynamics:"
              f" {', '.join(f.name for f in files)}. */\n")
    return header + codegen.arm_unit(list(models.items()), n=plan.network.n_joints), files, robot_model


def generate_source(run: Plan | Scenario) -> tuple[str, list[Path], np.ndarray]:
    """(C source as one translation unit: the generated part, then the core;
    model files, (N,) model index of each robot)."""
    plan = as_plan(run)
    model, files, robot_model = model_source(plan)
    return model + "\n" + core_source(plan.network.n_joints), files, robot_model


@functools.cache
def _load(path: Path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(path))
    lib.ds_create.restype = ctypes.c_void_p
    lib.ds_create.argtypes = [ctypes.POINTER(Tables)]
    lib.ds_free.argtypes = [ctypes.c_void_p]
    lib.ds_init.argtypes = [ctypes.c_void_p]
    lib.ds_time.restype = ctypes.c_double
    lib.ds_time.argtypes = [ctypes.c_void_p]
    lib.ds_state_size.restype = ctypes.c_long
    lib.ds_state_size.argtypes = [ctypes.c_void_p]
    lib.ds_get_state.argtypes = [ctypes.c_void_p, _dbl_p]
    lib.ds_set_state.argtypes = [ctypes.c_void_p, _dbl_p]
    lib.ds_step_to.argtypes = [ctypes.c_void_p, ctypes.c_double, _dbl_p]
    lib.ds_outputs.argtypes = [ctypes.c_void_p] + [_dbl_p] * 4
    lib.ds_run.argtypes = [ctypes.c_void_p, ctypes.c_long, _dbl_p, ctypes.c_long, _dbl_p,
                           _dbl_p, _dbl_p, _dbl_p, _dbl_p, ctypes.POINTER(ctypes.c_long)]
    lib.ds_torques.argtypes = [ctypes.c_void_p, ctypes.c_long, _dbl_p, _dbl_p, _dbl_p, _dbl_p]
    lib.ds_arm_terms.restype = ctypes.c_int
    lib.ds_arm_terms.argtypes = [ctypes.c_int, _int_p, _dbl_p, _dbl_p, _dbl_p, _dbl_p, _dbl_p, _dbl_p, _dbl_p,
                                 _dbl_p, _int_p]
    lib.ds_init_at.argtypes = [ctypes.c_void_p, ctypes.c_double]
    lib.ds_hold_leader.argtypes = [ctypes.c_void_p, _dbl_p]
    lib.ds_desired.argtypes = [ctypes.c_void_p, ctypes.c_double, _dbl_p]
    return lib


def program(run: Plan | Scenario, *, cache: Path | None = None) -> Program:
    """Generates (or reads from the cache) and compiles the plan's C code
    (a Scenario is prepared first).  RunRefused where no C compiler is
    found.  The core compiles in the background while the arms' code is
    generated (`generate_s`); `compile_s` is the compiler's time after
    that."""
    plan = as_plan(run)
    build.require_compiler()
    cache = build.cache_dir() if cache is None else cache
    start = time.perf_counter()
    core = core_source(plan.network.n_joints)
    with build.ObjectFile(core, cache=cache) as core_object:
        model, files, robot_model = model_source(plan)
        generated = time.perf_counter()
        path, hit = build.compile_library([model, core], cache=cache, started={core: core_object})
    return Program(source=model + "\n" + core, library=_load(path), path=path, models=files,
                   robot_model=robot_model, generate_s=generated - start,
                   compile_s=time.perf_counter() - generated, cache_hit=hit)


def _ptr(array: np.ndarray, kind):
    return array.ctypes.data_as(kind)


def _out(array: np.ndarray | None):
    return None if array is None else _ptr(array, _dbl_p)


class Simulation:
    """One simulation of a plan's network in the C core, at t = 0.

    Arrays are (N, n): joints in rad, torques in N·m.  `method` 'rk4',
    'dopri5' (Dormand-Prince 5 at a fixed step) or 'rk6' (Butcher's
    sixth-order method), `substeps` integrator steps per communication
    period.  Where a robot's controller model is its arm (mass scale 1) the
    loop uses τ − b = M v̇_des, so q̈ = v̇_des + M⁻¹ τ_ext, exactly (an
    algebraic identity; the arm's terms are then evaluated only for τ and
    external torques); `full_dynamics` evaluates both sides in every
    derivative as the Diagram does.

    A plan with lost or late messages follows its arrival schedule
    (`Plan.schedule`, over the run's periods; `held` (n_periods, L): another
    schedule of the same links, e.g. another seed's); `step_to` past its
    last period raises ValueError.
    """

    def __init__(self, prog: Program, run: Plan | Scenario, *, method: str = DEFAULT_METHOD,
                 substeps: int = DEFAULT_SUBSTEPS, full_dynamics: bool = False,
                 held: np.ndarray | None = None):
        self._sim = None
        plan = as_plan(run)
        net, table = plan.network, plan.network.table
        self.network = net
        self.schedule = plan.schedule
        self._lib = prog.library
        N, n = net.n_robots, net.n_joints
        p = trajectory_parameters(plan.scenario)
        arrays = {
            "model": np.ascontiguousarray(prog.robot_model, dtype=np.int32),
            "scale": np.full(N, float(plan.scenario.controller_model.mass_scale)),
            "kp": net.kp, "kd": net.kd, "lam": net.lam,
            "ptr": table.ptr, "sender": table.sender, "steps": table.steps,
            "beta": table.beta, "weight": table.weight, "own_max": table.longest,
            "traj": np.stack([p["offset"], p["amplitude"], p["frequency"], p["phase"]]),
            "q0": net.q0, "v0": net.v0, "m0": net.initial_messages(),
            "held": plan.held if held is None else held,
        }
        arrays = {k: np.ascontiguousarray(a, dtype=np.int32 if a.dtype.kind == "i" else float)
                  for k, a in arrays.items()}
        # ctypes needs a valid pointer even for an empty link table.
        n_periods = len(arrays["held"])
        for key in ("sender", "steps", "beta", "weight"):
            if arrays[key].size == 0:
                arrays[key] = np.zeros(1, dtype=arrays[key].dtype)
        depth = int(arrays["steps"].max()) + 1              # ds_create adds the schedule's ages
        tables = Tables(N, len(net.links), depth, int(substeps), METHODS[method],
                        int(net.model == DelayModel.LOCAL), int(net.direct), int(not full_dynamics),
                        net.period, DIVERGENCE_RAD,
                        *(_ptr(arrays[f], _int_p if arrays[f].dtype == np.int32 else _dbl_p)
                          for f in ("model", "scale", "kp", "kd", "lam", "ptr", "sender",
                                    "steps", "beta", "weight", "own_max", "traj", "q0", "v0",
                                    "m0")),
                        n_periods, _ptr(arrays["held"], _int_p) if n_periods else None)
        handle = self._lib.ds_create(ctypes.byref(tables))
        if not handle:
            raise RunRefused(f"simulation.engine: native: out of memory for {N} robots")
        self._sim = ctypes.c_void_p(handle)
        self._shape = (N, n)
        self.output_s = 0.0             # the last run's torque computation (s)

    def close(self) -> None:
        if self._sim is not None:
            self._lib.ds_free(self._sim)
            self._sim = None

    def __del__(self):
        self.close()

    @property
    def time(self) -> float:
        """The current time, s."""
        return self._lib.ds_time(self._sim)

    def step_to(self, t: float, tau_ext: np.ndarray | None = None) -> int:
        """Advances to `t` (s) with `tau_ext` (N, n) N·m held (None: zero);
        0, or 1 when a joint passed the divergence bound."""
        torque = None if tau_ext is None else np.ascontiguousarray(
            np.broadcast_to(tau_ext, self._shape), dtype=float)
        status = self._lib.ds_step_to(self._sim, float(t), _out(torque))
        if status < 0:
            raise ValueError(f"step_to({t}): {self._refusal(status)}")
        return status

    def _refusal(self, status: int) -> str:
        """Why the C core refused to advance (its status −1 or −2)."""
        if status == -2:
            return (f"the arrival schedule ends at period {self.schedule.n_periods - 1}"
                    f" (t = {self.time:g} s)")
        return f"the simulation is already at {self.time} s"

    def start_at(self, t0: float) -> None:
        """Back to the initial conditions, at start time `t0` (s) instead of 0
        (`ds_init_at`: off the period grid the initial messages stay in the
        delay lines until the next boundary)."""
        self._lib.ds_init_at(self._sim, float(t0))

    def hold_leader(self, desired: np.ndarray | None) -> None:
        """Holds the desired trajectory `desired` (3, n): q_d, q̇_d, q̈_d,
        constant until the next call, in place of the scenario's sine (None:
        the sine again)."""
        d = None if desired is None else np.ascontiguousarray(
            np.broadcast_to(desired, (3, self._shape[1])), dtype=float)
        self._lib.ds_hold_leader(self._sim, _out(d))

    def desired(self, t: float | None = None) -> np.ndarray:
        """q_d, q̇_d, q̈_d (3, n) in force at `t` (s; None: the current time):
        the held leader, else the scenario's sine."""
        d = np.empty((3, self._shape[1]))
        self._lib.ds_desired(self._sim, self.time if t is None else float(t), _out(d))
        return d

    def outputs(self) -> dict[str, np.ndarray]:
        """q, v, e2, tau (N, n) at the current time."""
        out = {key: np.empty(self._shape) for key in SIGNALS}
        self._lib.ds_outputs(self._sim, *(_out(out[k]) for k in SIGNALS))
        return out

    def get_state(self) -> np.ndarray:
        """The whole state (time, period, held inputs, message rings, q, q̇,
        z1, z2) as one array."""
        state = np.empty(self._lib.ds_state_size(self._sim))
        self._lib.ds_get_state(self._sim, _out(state))
        return state

    def set_state(self, state: np.ndarray) -> None:
        state = np.ascontiguousarray(state, dtype=float)
        if state.shape != (self._lib.ds_state_size(self._sim),):
            raise ValueError(f"set_state: expected {self._lib.ds_state_size(self._sim)} numbers")
        self._lib.ds_set_state(self._sim, _out(state))

    def _call_run(self, log_t: np.ndarray, torque: np.ndarray | None, logs: dict) -> tuple[int, int]:
        """One `ds_run` to the instants `log_t` into `logs` (views of the
        run's arrays, None: not logged); (samples logged, status)."""
        n_logged = ctypes.c_long(0)
        n_tau = 0 if torque is None else len(torque)
        status = self._lib.ds_run(self._sim, len(log_t), _out(log_t), n_tau, _out(torque),
                                  *(_out(a) for a in logs.values()), ctypes.byref(n_logged))
        if status < 0:
            raise ValueError("run: logging instants must be ascending and not in the past" if status == -1
                             else f"run: {self._refusal(status)}")
        return n_logged.value, status

    def _run_chunks(self, log_t: np.ndarray, torque: np.ndarray | None, logs: dict) -> tuple[int, int]:
        """Runs to `log_t` in C calls of at most CHUNK_PERIODS periods (a gap
        between two instants longer than that is crossed by unlogged stops),
        so that Python handles signals between them; (samples logged,
        status of the last call)."""
        h = self.network.period
        scratch = {key: None if a is None else np.empty((1, *self._shape)) for key, a in logs.items()}
        done = 0
        while done < len(log_t):
            limit = self.time + CHUNK_PERIODS * h
            end = int(np.searchsorted(log_t, limit, side="right"))
            if end == done:                      # a long gap: stop on the way, unlogged
                stop = np.array([timegrid.snap(np.floor(limit / h) * h, h)])
                _, status = self._call_run(stop, torque, scratch)
                if status:                       # diverged: log the next instant and stop
                    end = done + 1
                else:
                    continue
            logged, status = self._call_run(log_t[done:end], torque,
                                            {k: None if a is None else a[done:end] for k, a in logs.items()})
            done += logged
            if status:
                return done, status
        return done, 0

    def run(self, log_t: np.ndarray, tau_ext: np.ndarray | None = None, *,
            signals: tuple[str, ...] = SIGNALS):
        """Runs to the logging instants `log_t` (T,) s with `tau_ext`
        (periods, N, n) held per period (None: zero).  Returns (q, v, e2,
        tau) (T', N, n) with T' ≤ T samples (fewer where the run diverged),
        and whether it diverged.  A signal left out of `signals` is None and
        costs nothing.  τ is computed after the run from the logged q, q̇ and
        v̇_des (`ds_torques`: the arms' terms at every sample), in
        `output_s` seconds (as the exact engine's torques)."""
        unknown = set(signals) - set(SIGNALS)
        if unknown:
            raise ValueError(f"run: unknown signals {sorted(unknown)}; choose from {SIGNALS}")
        log_t = np.ascontiguousarray(log_t, dtype=float)
        logged = {*signals, *(("q", "v", "vdot") if "tau" in signals else ())} - {"tau"}
        logs = {key: np.empty((len(log_t), *self._shape)) if key in logged else None
                for key in ("q", "v", "e2", "vdot")}
        torque = None if tau_ext is None else np.ascontiguousarray(tau_ext, dtype=float)
        n, status = self._run_chunks(log_t, torque, logs)

        out = {key: None if a is None else a[:n] for key, a in logs.items()}
        self.output_s = 0.0
        if "tau" in signals:
            start = time.perf_counter()
            out["tau"] = np.empty((n, *self._shape))
            self._lib.ds_torques(self._sim, n, *(_out(out[k]) for k in ("q", "v", "vdot", "tau")))
            self.output_s = time.perf_counter() - start
        return [out[key] if key in signals else None for key in SIGNALS], status == 1


TauExt = np.ndarray | Callable[[float], np.ndarray] | None


def torque_schedule(plan: Plan, tau_ext: TauExt) -> np.ndarray | None:
    """External torques per communication period (periods, N, n) N·m, row k
    held on (t_k, t_{k+1}]: from an array of that shape, or a function of
    t_k returning (N, n) (or anything that broadcasts to it)."""
    if tau_ext is None:
        return None
    h, N, n = plan.grid.period, plan.network.n_robots, plan.network.n_joints
    if callable(tau_ext):
        return np.stack([np.broadcast_to(tau_ext(k * h), (N, n)) for k in range(plan.grid.torque_periods)])
    schedule = np.asarray(tau_ext, dtype=float)
    if schedule.ndim != 3 or schedule.shape[1:] != (N, n):
        raise ValueError(f"tau_ext: expected (periods, {N}, {n}), got {schedule.shape}")
    return schedule


def default_substeps(plan: Plan) -> int:
    """Integrator steps per period: DEFAULT_SUBSTEPS, more where
    `simulation.integrator.max_step` asks for a shorter step."""
    return max(DEFAULT_SUBSTEPS, plan.grid.substeps(plan.scenario.simulation.integrator.max_step))


class NativeEngine(Engine):
    """The generated C core (`core.c` and the arms' code, compiled and
    cached): the same Result and metrics as the other engines (`engine:
    native`).

    `build_time_s` is code generation, compilation and the network's tables
    (also apart: `generate_time_s`, `compile_time_s`, `cache_hit`,
    `tables_time_s`: arrays and ds_create); `wall_time_s` the run (the C
    loop with its logging of q, q̇, e2 and v̇_des), `output_time_s` the
    torques computed from them after it (as the exact engine reports them).
    """

    name = EngineName.NATIVE

    def check(self, plan: Plan) -> list[str]:
        """No C compiler, or a joint other than revolute and fixed (model
        error, joint damping, external torques and any logging period are
        all within its equations); ScenarioError where an arm model does not
        load.  Nothing is built."""
        try:
            build.require_compiler()
        except RunRefused as e:
            return [str(e)]
        return plan.unsupported_joints(engine=self.name)

    def _run(self, plan: Plan, *, tau_ext: TauExt = None, method: str = DEFAULT_METHOD,
             substeps: int | None = None, full_dynamics: bool = False,
             signals: tuple[str, ...] = SIGNALS) -> Result:
        """tau_ext: external torques, None (zero), an array (periods, N, n)
        N·m held per communication period, or a function of the period's
        start time t_k (s) giving (N, n).  substeps: integrator steps per
        period (default `default_substeps`).  full_dynamics: see
        `Simulation`.  signals: what is logged, a subset of SIGNALS (q
        always: the metrics need it); the Result holds only those (without
        "tau" the arms' terms are not evaluated for the log)."""
        substeps = default_substeps(plan) if substeps is None else substeps
        prog = program(plan)
        start = time.perf_counter()
        simulation = Simulation(prog, plan, method=method, substeps=substeps, full_dynamics=full_dynamics)
        torques = torque_schedule(plan, tau_ext)
        t = plan.grid.log_times
        tables_s = time.perf_counter() - start
        start = time.perf_counter()
        arrays, diverged = simulation.run(t, torques, signals=("q", *signals))
        simulation.close()
        wall = time.perf_counter() - start - simulation.output_s
        logged = dict(zip(SIGNALS, arrays))
        t = t[: len(logged["q"])]
        q_d = desired(plan.scenario, t)[0]
        metrics = compute_metrics(t=t, q=logged["q"], q_d=q_d, diverged_at=float(t[-1]) if diverged else None,
                                  engine=self.name)
        metrics.wall_time_s, metrics.output_time_s = wall, simulation.output_s
        metrics.build_time_s = prog.build_s + tables_s
        metrics.generate_time_s, metrics.compile_time_s = prog.generate_s, prog.compile_s
        metrics.tables_time_s, metrics.cache_hit = tables_s, prog.cache_hit
        metrics.integrator = (f"{method}, {substeps} steps per period"
                              + (", full dynamics" if full_dynamics else ""))
        return make_result(scenario=plan.scenario, metrics=metrics, t=t, q_d=q_d, signals=logged,
                           schedule=plan.schedule)

    def run_held(self, plan: Plan, held: np.ndarray, *, method: str = DEFAULT_METHOD,
                 substeps: int | None = None) -> list[Metrics]:
        """The metrics of the plan run under each arrival schedule of held
        (B, n_periods, L) (a seed sweep's batch, `drakesync.exact.draws`):
        one compiled library, one `Simulation` per schedule logging q only,
        no torques; each equal to `run`'s under that schedule (no external
        torque).  `build_time_s` includes the library's share per run."""
        self.require(plan)
        substeps = default_substeps(plan) if substeps is None else substeps
        prog = program(plan)
        t = plan.grid.log_times
        q_d = desired(plan.scenario, t)[0]
        metrics = []
        for schedule in held:
            start = time.perf_counter()
            simulation = Simulation(prog, plan, method=method, substeps=substeps, held=schedule)
            tables_s = time.perf_counter() - start
            start = time.perf_counter()
            (q, *_), diverged = simulation.run(t, None, signals=("q",))
            simulation.close()
            m = compute_metrics(t=t[:len(q)], q=q, q_d=q_d[:len(q)], engine=self.name,
                                diverged_at=float(t[len(q) - 1]) if diverged else None)
            m.wall_time_s, m.build_time_s = time.perf_counter() - start, prog.build_s / len(held) + tables_s
            metrics.append(m)
        return metrics


NATIVE = NativeEngine()
