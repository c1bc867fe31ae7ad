"""The benchmark: every engine and two oracles on networks of 3 to 1000 robots.

    python benchmarks/bench.py            # N = 3, 10, 30, 100, 1000; 30 s; 3 repeats
    python benchmarks/bench.py --short    # N = 3, 10; 2 s; 1 repeat (the test suite)
    python benchmarks/bench.py --arms     # the 7-joint network (arms7.yaml) beside paper.yaml

In one process, for each size (N = 3 is the paper scenario, larger N
`drakesync.random_networks.random_network(N, seed=1)`; τ = 0.5 s, `paper` model),
it runs with repeats interleaved:

- `diagram`: the Drake Diagram with the Python controller,
- `diagram-compiled`: the same with `simulation.controller: compiled`
  (skipped with a note where that controller is not available),
- `exact`: the exact sampled-data engine (`simulation.engine: exact`),
- `native`: the native engine (`simulation.engine: native`) at its default
  integrator; `native-rk4`: the same C loop with RK4 at one step per period
  logging q only (the Numba oracle's derivative evaluations and output; the
  other native rows log q, q̇, e2 and v̇_des, and compute τ from them after
  the run, the note's torques); `native-full`: the default
  integrator evaluating the arms' dynamics in every derivative, as a run
  with model error must,
- `numpy-rk4`, `numba-rk4`: the oracles of `oracles.py`, fixed-step RK4 at
  the communication period.

Both Diagrams integrate with fixed-step RK5 at the communication period (the
delay grid pins every integrator to ≤ h anyway; ≈2e-8 rad on the paper
scenario).  Every engine's q is compared with a reference run in the same
process: the Numba oracle with REFERENCE_SUBSTEPS RK4 steps per period
(its error falls as the fourth power of the step: ≈4e-11 rad).  An engine
whose estimated run (from the previous size, linear in N) exceeds --budget
seconds is skipped with a note.

Cost is the median over repeats of the time advancing the simulation per
simulated second (`wall_time_s` of the metrics for the engines); peak memory
the rise of the process's peak resident set over its size before the run
(build and run); build time the engine's `build_time_s`.  Writes
benchmarks/results.json and benchmarks/cost.png (or under --out).

`--arms` measures instead, in one process, diagrams/arms7.yaml (four 7-joint
arms) beside the paper scenario as the reference, at mass scales 1 and 1.3,
repeats interleaved (medians): the native engine's build with an empty
cache (cold), then in a new process (warm) and again in the first process
(rebuild: the traced code kept as well), its run per simulated second (the
wall time of the metrics, and the thread's CPU time of the same advance,
which the other work of a loaded machine moves less) and its distance from
a tight Diagram run (RK5, accuracy 1e-10) of the same scenario, and the
exact engine's build, run and distance (mass scale 1 only: it refuses
model error).  Writes arms.json under --out (default
benchmarks/).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import importlib.util
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # as the CLI: idle BLAS threads spin on 2 cores

import numpy as np  # noqa: E402 (after the thread setting)
import oracles  # noqa: E402

from drakesync.native import NATIVE as NATIVE_ENGINE
from drakesync.native import engine as native_engine
from drakesync.plan import prepare
from drakesync.random_networks import random_network
from drakesync.results import RunStatus
from drakesync.scenario import Engine as EngineName
from drakesync.scenario import Scenario, load_scenario
from drakesync.simulate import simulate

HERE = Path(__file__).resolve().parent
PAPER = HERE.parent / "diagrams" / "paper.yaml"
SIZES = (3, 10, 30, 100, 1000)
SHORT_SIZES = (3, 10)
DELAY_S = 0.5
SEED = 1
REFERENCE_SUBSTEPS = 16
DIAGRAM_INTEGRATOR = {"scheme": "runge_kutta5", "error_control": False, "max_step": 0.01}
# The issue's targets for the exact engine, s per simulated s.
EXACT_TARGETS = {3: 1e-4, 100: 3e-3, 1000: 3e-2}
# Issue 14's targets for the native engine at its default accuracy.
NATIVE_TARGETS = {3: 2e-4, 100: 5e-3, 1000: 1e-1}
# The native rows: engine name -> NATIVE.run options.
NATIVE = {"native": {}, "native-rk4": {"method": "rk4", "substeps": 1, "signals": ("q",)},
          "native-full": {"full_dynamics": True}}
MEMORY_CHECK = {"n_robots": 1000, "duration": 60.0, "log_period": 0.01, "limit_mb": 2048.0}
ENGINES = ("diagram", "diagram-compiled", "exact", *NATIVE, "numpy-rk4", "numba-rk4")


@dataclasses.dataclass
class Run:
    """One timed run: q (T, N, n) rad, seconds, MB."""

    q: np.ndarray
    run_s: float
    build_s: float
    peak_mb: float | None
    output_s: float | None = None    # exact, native: torques at the logged samples, after the run


@functools.cache
def scenario_for(n_robots: int, duration: float) -> Scenario:
    """The paper scenario for N = 3, else a random network; τ = DELAY_S
    (made once: a 1000-robot scenario takes minutes to validate)."""
    if n_robots == 3:
        return load_scenario(PAPER, overrides={"simulation.duration": duration,
                                               "communication.delay": DELAY_S})
    return random_network(n_robots, SEED, delay=DELAY_S, duration=duration)


def _variant(scenario: Scenario, **simulation) -> Scenario:
    """The scenario with `simulation` fields replaced (dataclasses.replace:
    `with_overrides` re-validates through YAML, minutes at N = 1000)."""
    sim = scenario.simulation
    if "integrator" in simulation:
        simulation["integrator"] = dataclasses.replace(sim.integrator, **simulation["integrator"])
    return dataclasses.replace(scenario, simulation=dataclasses.replace(sim, **simulation))


def _status_kb(key: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    raise KeyError(key)


def _measured(function):
    """(result, peak MB above the resident set before the call); the peak is
    None where the kernel does not let a process reset its high-water mark."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        before = _status_kb("VmRSS")
    except OSError:
        return function(), None
    result = function()
    return result, (_status_kb("VmHWM") - before) / 1024


def run_engine(engine: str, scenario: Scenario) -> Run:
    """Builds and runs one engine on `scenario`."""
    if engine.startswith("diagram"):
        controller = "compiled" if engine == "diagram-compiled" else "python"
        variant = _variant(scenario, engine="diagram", controller=controller,
                           integrator=DIAGRAM_INTEGRATOR)
    elif engine == "exact":
        variant = _variant(scenario, engine="exact")
    elif engine in NATIVE:
        variant = _variant(scenario, engine="native")
    else:
        return _run_oracle(engine, scenario)
    if engine in NATIVE:
        result, peak = _measured(lambda: NATIVE_ENGINE.run(variant, **NATIVE[engine]))
    else:
        result, peak = _measured(lambda: simulate(variant))
    m = result.metrics
    if m.status == RunStatus.DIVERGED:
        raise RuntimeError(f"{engine} diverged at t = {m.diverged_at_s} s")
    return Run(result.q, m.wall_time_s, m.build_time_s, peak, m.output_time_s)


def _run_oracle(engine: str, scenario: Scenario, *, substeps: int = 1) -> Run:
    def run():
        start = time.perf_counter()
        problem = oracles.prepare(scenario)
        if engine == "numba-rk4":
            oracles.compile_numba()
        built = time.perf_counter()
        function = oracles.run_numba if engine == "numba-rk4" else oracles.run_numpy
        _, q = function(problem, substeps=substeps)
        return q, built - start, time.perf_counter() - built
    (q, build, wall), peak = _measured(run)
    return Run(q, wall, build, peak)


def compiled_available(scenario: Scenario) -> str | None:
    """None where `simulation.controller: compiled` runs, else why not."""
    if importlib.util.find_spec("drakesync.controller_compiled") is None:
        return "drakesync.controller_compiled is not in the package yet"
    try:
        simulate(_variant(scenario, controller="compiled", duration=0.05))
    except Exception as e:  # whatever stops it, the table says so
        return f"compiled controller fails: {type(e).__name__}: {str(e).splitlines()[0][:120]}"
    return None


def max_dq(q: np.ndarray, reference: np.ndarray) -> float:
    if q.shape != reference.shape:
        return float("inf")
    return float(np.max(np.abs(q - reference)))


def machine() -> dict:
    """The machine the numbers came from."""
    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        lscpu = ""
    info = dict(line.split(":", 1) for line in lscpu.splitlines() if ":" in line)
    import importlib.metadata

    import numba
    return {
        "cpu": info.get("Model name", platform.processor()).strip(),
        "cpus": info.get("CPU(s)", "?").strip(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "drake": importlib.metadata.version("drake"),
        "platform": platform.platform(),
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }


def _notes(n_robots: int, *, duration: float, budget: float, skipped_for_good: dict,
           last_cost: dict) -> dict:
    """engine -> why it does not run at N = n_robots: not available at all,
    or its cost per simulated second at the last N (last_cost: engine ->
    (N, s per sim s)), scaled linearly in N, puts a run over `budget` s."""
    notes = {}
    for engine in ENGINES:
        if engine in skipped_for_good:
            notes[engine] = skipped_for_good[engine]
        elif engine in last_cost:
            n_prev, cost = last_cost[engine]
            estimate = cost * duration * n_robots / n_prev
            if estimate > budget:
                notes[engine] = (f"skipped: about {estimate:.0f} s per run (from N = {n_prev})"
                                 f" > budget {budget:.0f} s")
    return notes


def _repeated_runs(scenario: Scenario, *, repeats: int, notes: dict) -> dict:
    """engine -> its Runs, the engines interleaved `repeats` times; an
    engine that fails gets a note in `notes` instead of more runs."""
    runs = {e: [] for e in ENGINES}
    for _ in range(repeats):
        for engine in ENGINES:
            if engine in notes:
                continue
            try:
                runs[engine].append(run_engine(engine, scenario))
            except Exception as e:  # a failing engine is a row, not a crash
                notes[engine] = f"failed: {type(e).__name__}: {str(e).splitlines()[0][:120]}"
    return runs


def _row(n_robots: int, engine: str, done: list, *, note: str, duration: float,
         reference: np.ndarray) -> dict:
    """One results row: the medians of an engine's runs (`done`) at N."""
    row = {"n_robots": n_robots, "engine": engine, "note": note}
    if not done or note:
        return row
    cost = statistics.median(r.run_s for r in done) / duration
    peaks = [r.peak_mb for r in done if r.peak_mb is not None]
    row.update({
        "s_per_sim_s": cost,
        "real_time_factor": 1.0 / cost,
        "runs_s": [r.run_s for r in done],
        "build_s": statistics.median(r.build_s for r in done),
        "peak_mb": max(peaks) if peaks else None,
        "max_dq_rad": max(max_dq(r.q, reference) for r in done),
    })
    if done[0].output_s:                      # the torques computed apart from the run
        row["output_s_per_sim_s"] = statistics.median(r.output_s for r in done) / duration
    return row


def benchmark(*, sizes, duration: float, repeats: int, budget: float) -> dict:
    """Runs every engine on every size; returns the results document."""
    rows, skipped_for_good, last_cost = [], {}, {}
    paper = scenario_for(3, duration)
    why = compiled_available(paper)
    if why:
        skipped_for_good["diagram-compiled"] = why
    for n_robots in sizes:
        start = time.perf_counter()
        scenario = scenario_for(n_robots, duration)
        print(f"N = {n_robots}: scenario {time.perf_counter() - start:.1f} s", flush=True)
        reference = _run_oracle("numba-rk4", scenario, substeps=REFERENCE_SUBSTEPS).q
        notes = _notes(n_robots, duration=duration, budget=budget, skipped_for_good=skipped_for_good,
                       last_cost=last_cost)
        runs = _repeated_runs(scenario, repeats=repeats, notes=notes)
        size_rows = [_row(n_robots, engine, runs[engine], note=notes.get(engine, ""), duration=duration,
                          reference=reference) for engine in ENGINES]
        costs = {row["engine"]: row["s_per_sim_s"] for row in size_rows if "s_per_sim_s" in row}
        last_cost.update({engine: (n_robots, cost) for engine, cost in costs.items()})
        for row in size_rows:
            if "s_per_sim_s" in row and costs.get("numba-rk4"):
                row["ratio_to_numba"] = row["s_per_sim_s"] / costs["numba-rk4"]
        rows.extend(size_rows)
        print(table(size_rows), flush=True)
    return {
        "machine": machine(),
        "settings": {"sizes": list(sizes), "duration_s": duration, "repeats": repeats,
                     "delay_s": DELAY_S, "seed": SEED, "budget_s": budget,
                     "reference": f"numba-rk4 with {REFERENCE_SUBSTEPS} steps per period",
                     "diagram_integrator": DIAGRAM_INTEGRATOR},
        "results": rows,
    }


def memory_check(scenario: Scenario, engine: str = "exact") -> dict:
    """An engine's peak memory over MEMORY_CHECK's run."""
    variant = _variant(scenario, engine=engine, duration=MEMORY_CHECK["duration"],
                       log_period=MEMORY_CHECK["log_period"])
    result, peak = _measured(lambda: simulate(variant))
    return {**MEMORY_CHECK, "engine": engine, "peak_mb": peak,
            "wall_time_s": result.metrics.wall_time_s,
            "output_time_s": result.metrics.output_time_s}


def _fmt(value, spec, empty="—"):
    return empty if value is None else format(value, spec)


def table(rows: list[dict]) -> str:
    """The results as a Markdown table."""
    lines = ["| N | engine | s per sim s | real-time factor | × Numba | peak MB | build s"
             " | max abs Δq rad | note |",
             "|---:|---|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        targets = {"exact": EXACT_TARGETS, "native": NATIVE_TARGETS}.get(r["engine"], {})
        target = targets.get(r["n_robots"])
        note = r["note"] or "; ".join(filter(None, [
            f"target ≤ {target:g}" if target else "",
            f"torques {r['output_s_per_sim_s']:.1e} s per sim s" if "output_s_per_sim_s" in r else ""]))
        lines.append(
            f"| {r['n_robots']} | {r['engine']} | {_fmt(r.get('s_per_sim_s'), '.2e')}"
            f" | {_fmt(r.get('real_time_factor'), '.3g')} | {_fmt(r.get('ratio_to_numba'), '.3g')}"
            f" | {_fmt(r.get('peak_mb'), '.0f')} | {_fmt(r.get('build_s'), '.2f')}"
            f" | {_fmt(r.get('max_dq_rad'), '.1e')} | {note} |")
    return "\n".join(lines)


def plot(document: dict, path: Path) -> None:
    """Log-log cost against N, one line per engine, the exact targets marked."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for engine in ENGINES:
        points = [(r["n_robots"], r["s_per_sim_s"]) for r in document["results"]
                  if r["engine"] == engine and "s_per_sim_s" in r]
        if points:
            ax.loglog(*zip(*points), "o-", label=engine)
    ax.loglog(list(EXACT_TARGETS), list(EXACT_TARGETS.values()), "k_", markersize=14,
              label="exact target")
    ax.set_xlabel("robots N")
    ax.set_ylabel("wall s per simulated s")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title(f"τ = {DELAY_S} s, {document['settings']['duration_s']:g} s simulated")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# --- the arm network (--arms) ----------------------------------------------------

ARMS = HERE.parent / "diagrams" / "arms7.yaml"
ARMS_DURATION_S = 10.0
ARMS_MASS_SCALES = (1.0, 1.3)
TIGHT_DIAGRAM = {"simulation.engine": EngineName.DIAGRAM, "simulation.integrator.scheme": "runge_kutta5",
                 "simulation.integrator.accuracy": 1e-10}
# issue 24's targets for the 7-joint network (the paper scenario's rows are their reference)
ARMS_TARGETS = {(EngineName.NATIVE, "cold build s"): 5.0, (EngineName.NATIVE, "warm build s"): 0.2,
                (EngineName.NATIVE, "rebuild in process s"): 0.2,
                (EngineName.NATIVE, "s per sim s"): 1e-3, (EngineName.NATIVE, "CPU s per sim s"): 1e-3,
                (EngineName.EXACT, "build s"): 2.0}


def _with_empty_cache(function):
    """function() with the native build cache in a new, empty folder."""
    before = os.environ.get("XDG_CACHE_HOME")
    with tempfile.TemporaryDirectory(prefix="drakesync-bench-") as cache:
        os.environ["XDG_CACHE_HOME"] = cache
        try:
            return function()
        finally:
            os.environ.pop("XDG_CACHE_HOME")
            if before is not None:
                os.environ["XDG_CACHE_HOME"] = before


# A native run in a new process, printing its build time (the cache as it is).
_NEW_PROCESS_RUN = ("import json, sys\n"
                    "from drakesync.scenario import load_scenario\n"
                    "from drakesync.simulate import simulate\n"
                    "scenario = load_scenario(sys.argv[1], overrides=json.loads(sys.argv[2]))\n"
                    "print(simulate(scenario).metrics.build_time_s)\n")


def _build_in_new_process(path: Path, overrides: dict) -> float:
    """The native engine's build_time_s of a run of `path` in a new Python
    process (what a user's next command sees)."""
    done = subprocess.run([sys.executable, "-c", _NEW_PROCESS_RUN, str(path), json.dumps(overrides)],
                          capture_output=True, text=True, check=True, cwd=HERE)
    return float(done.stdout.split()[-1])


def _native_cpu_s(scenario: Scenario) -> float:
    """The thread's CPU time of the native engine's advance of `scenario`
    (`Simulation.run` without τ: what `wall_time_s` times), s per simulated s."""
    plan = prepare(scenario)
    simulation = native_engine.Simulation(native_engine.program(plan), plan,
                                          substeps=native_engine.default_substeps(plan))
    start = time.thread_time()
    simulation.run(plan.grid.log_times, signals=("q", "v", "e2"))
    spent = time.thread_time() - start
    simulation.close()
    return spent / scenario.simulation.duration


def _arms_repeat(path: Path, overrides: dict) -> tuple[dict, dict]:
    """One repeat of `path` with `overrides`: ({(engine, measurement):
    value}, {engine: q}).  The native engine built into an empty cache
    (cold), then in a new process (warm: the library cached, the arms
    traced again) and once more in this one (rebuild: the traced code kept
    too); its run the last one's."""
    overrides = {**overrides, "simulation.engine": EngineName.NATIVE}
    native = load_scenario(path, overrides=overrides)
    def builds():
        return simulate(native), _build_in_new_process(path, overrides), simulate(native)
    cold, warm_s, again = _with_empty_cache(builds)
    duration = native.simulation.duration
    values = {(EngineName.NATIVE, "cold build s"): cold.metrics.build_time_s,
              (EngineName.NATIVE, "warm build s"): warm_s,
              (EngineName.NATIVE, "rebuild in process s"): again.metrics.build_time_s,
              (EngineName.NATIVE, "s per sim s"): again.metrics.wall_time_s / duration,
              (EngineName.NATIVE, "CPU s per sim s"): _native_cpu_s(native)}
    q = {EngineName.NATIVE: again.q}
    if native.controller_model.mass_scale == 1.0:
        exact = simulate(load_scenario(path, overrides={**overrides, "simulation.engine": EngineName.EXACT}))
        values[(EngineName.EXACT, "build s")] = exact.metrics.build_time_s
        values[(EngineName.EXACT, "s per sim s")] = exact.metrics.wall_time_s / duration
        q[EngineName.EXACT] = exact.q
    return values, q


def arms_benchmark(*, duration: float = ARMS_DURATION_S, repeats: int = 3) -> list[dict]:
    """The --arms rows (module doc): one per (scenario, mass scale, engine,
    measurement), the run rows with `max_dq_rad` from the tight Diagram."""
    cases = {(name, scale): (path, {"simulation.duration": duration, "controller_model.mass_scale": scale})
             for name, path in (("paper", PAPER), ("arms7", ARMS)) for scale in ARMS_MASS_SCALES}
    references, defaults, samples, last_q = {}, {}, {case: [] for case in cases}, {}
    for case, (path, overrides) in cases.items():
        references[case] = simulate(load_scenario(path, overrides={**overrides, **TIGHT_DIAGRAM}))
        default = {**overrides, "simulation.engine": EngineName.DIAGRAM}
        defaults[case] = simulate(load_scenario(path, overrides=default))
        print(f"{case}: tight Diagram {references[case].metrics.wall_time_s:.1f} s", flush=True)
    for _ in range(repeats):                          # interleaved: each figure beside its reference
        for case, (path, overrides) in cases.items():
            values, last_q[case] = _arms_repeat(path, overrides)
            samples[case].append(values)
    rows = []
    for (name, scale), runs in samples.items():
        reference = references[(name, scale)]
        default = defaults[(name, scale)]
        rows += [{"scenario": name, "mass_scale": scale, "engine": "diagram (RK5 1e-10)",
                  "measurement": "s per sim s", "value": reference.metrics.wall_time_s / duration},
                 {"scenario": name, "mass_scale": scale, "engine": "diagram (default: RK3 1e-4)",
                  "measurement": "s per sim s", "value": default.metrics.wall_time_s / duration,
                  "max_dq_rad": max_dq(default.q, reference.q)}]
        for (engine, measurement) in runs[0]:
            row = {"scenario": name, "mass_scale": scale, "engine": engine, "measurement": measurement,
                   "value": statistics.median(run[(engine, measurement)] for run in runs),
                   "target": ARMS_TARGETS.get((engine, measurement)) if name == "arms7" else None}
            if measurement == "s per sim s":
                row["max_dq_rad"] = max_dq(last_q[(name, scale)][engine], reference.q)
            rows.append(row)
    return rows


def arms_table(rows: list[dict]) -> str:
    """The --arms rows as a Markdown table."""
    lines = ["| scenario | mass scale | engine | measurement | median | max abs Δq rad | target |",
             "|---|---:|---|---|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['scenario']} | {r['mass_scale']:g} | {r['engine']} | {r['measurement']}"
                     f" | {r['value']:.3g} | {_fmt(r.get('max_dq_rad'), '.1e')}"
                     f" | {_fmt(r.get('target'), 'g', '')} |")
    return "\n".join(lines)


def _main_arms(args) -> dict:
    duration, repeats = (0.6, 1) if args.short else (ARMS_DURATION_S, args.repeats or 3)
    document = {"machine": machine(), "duration_s": duration, "repeats": repeats,
                "rows": arms_benchmark(duration=duration, repeats=repeats)}
    document["machine_after"] = machine()["load_average"]
    print(arms_table(document["rows"]))
    print(f"machine: {document['machine']['cpu']}, load average {document['machine']['load_average']}"
          f" before, {document['machine_after']} after")
    out = args.out or HERE
    out.mkdir(parents=True, exist_ok=True)
    (out / "arms.json").write_text(json.dumps(document, indent=2) + "\n")
    return document


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--short", action="store_true",
                        help="N = 3 and 10, 2 s, one repeat (what the tests run)")
    parser.add_argument("--repeats", type=int, default=None)
    parser.add_argument("--budget", type=float, default=60.0,
                        help="skip an engine whose estimated run exceeds this (s)")
    parser.add_argument("--out", type=Path, default=None,
                        help="folder for results.json, cost.png (default: benchmarks/ for a full"
                             " run, the ignored results/bench-short/ for --short: the short run"
                             " never rewrites the tracked reference)")
    parser.add_argument("--arms", action="store_true",
                        help="the 7-joint network beside the paper scenario (module doc); with"
                             " --short 0.6 s and one repeat")
    args = parser.parse_args(argv)
    if args.arms:
        return _main_arms(args)
    if args.out is None:
        args.out = HERE.parent / "results" / "bench-short" if args.short else HERE
    sizes, duration = (SHORT_SIZES, 2.0) if args.short else (SIZES, 30.0)
    repeats = args.repeats or (1 if args.short else 3)
    document = benchmark(sizes=sizes, duration=duration, repeats=repeats, budget=args.budget)
    if not args.short:
        print("memory check ...", flush=True)
        big = scenario_for(MEMORY_CHECK["n_robots"], duration)
        for key, engine in (("memory_check", "exact"), ("memory_check_native", "native")):
            document[key] = memory_check(big, engine)
            print(f"memory: {engine}, N = 1000, 60 s, 10 ms logging: peak"
                  f" {_fmt(document[key]['peak_mb'], '.0f')} MB (limit 2048 MB)")
    print(table(document["results"]))
    m = document["machine"]
    print(f"machine: {m['cpu']}, {m['cpus']} CPUs, load average {m['load_average']}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(document, indent=2) + "\n")
    plot(document, args.out / "cost.png")
    return document


if __name__ == "__main__":
    main()
