"""Monte Carlo throughput (issue 26): runs per second of a seed sweep and the
README's 3200-run grid, each beside its reference, in one process.

    python benchmarks/bench_monte_carlo.py            # the rows of docs/performance.md
    python benchmarks/bench_monte_carlo.py --grid     # also the README's grid (minutes)
    python benchmarks/bench_monte_carlo.py --quick    # small sizes (the test suite)

The scenario is the paper's (diagrams/paper.yaml: 30 s per run, the exact
engine) with loss 0.6 and jitter 20 periods, so that every seed is its own
realisation.  Rows:

- `single-point path, 1 core`: `simulate()` of one seed after another in
  this process (prepare, checks, schedule, run, torques, metrics: what a
  sweep did per point before it ran chunks);
- `batched engine, 1 core`: `ExactEngine.run_seeds` on the same seeds
  (matrices once, schedules in one call, no torques); `N processes at
  once`: N processes doing so together, the compute limit of N cores under
  the machine's present load (the reference of the next row);
- `sweep marginal, N workers`: two sweeps of N1 and N2 seeds on one local
  cluster (started once), (N2 − N1) / (T2 − T1): what each further run
  costs, cluster start and the fixed costs of a sweep left out;
- `--grid`: the README's Monte Carlo grid (delay 0.75 s, loss × jitter
  4 × 4, 200 seeds; 3001 runs, the lossless cell being one run) through the
  command line with its local cluster, pictures and certified shares: with
  the certificate computed (a new folder), then cached (a new folder with
  the first one's certificates.json and margins.json).

Prints a Markdown table and the load average (the machine may be shared);
writes benchmarks/monte_carlo.json (or under --out).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import multiprocessing
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from drakesync.exact import EXACT
from drakesync.plan import prepare
from drakesync.scenario import load_scenario
from drakesync.simulate import simulate
from drakesync.sweep import dask_client, parse_axes, read_csv, run_sweep
from drakesync.sweep.runner import CHUNKS_PER_WORKER

HERE = Path(__file__).resolve().parent
PAPER = HERE.parent / "diagrams" / "paper.yaml"
LOSSY = {"communication.loss": 0.6, "communication.jitter": 20, "simulation.engine": "exact"}
GRID = ["simulation.engine=exact", "communication.delay=0.75", "communication.loss=0,0.3,0.6,0.9",
        "communication.jitter=0,10,20,40", "communication.seed=1:200:1"]


def single_point_rate(seeds: range) -> float:
    """Runs per second of `simulate()` one seed after another."""
    simulate(load_scenario(PAPER, overrides={**LOSSY, "communication.seed": 0}))     # warm
    start = time.perf_counter()
    for seed in seeds:
        simulate(load_scenario(PAPER, overrides={**LOSSY, "communication.seed": seed}))
    return len(seeds) / (time.perf_counter() - start)


def batched_rate(seeds: range) -> float:
    """Runs per second of `ExactEngine.run_seeds` (one call, build included)."""
    plan = prepare(load_scenario(PAPER, overrides=LOSSY))
    EXACT.run_seeds(plan, [0, 1])                                      # warm
    start = time.perf_counter()
    EXACT.run_seeds(plan, list(seeds))
    return len(seeds) / (time.perf_counter() - start)


def _batch_seconds(seeds: range) -> float:
    """Seconds of one `run_seeds` call on `seeds` (after a warm call): one
    process of `parallel_batched_rate`."""
    plan = prepare(load_scenario(PAPER, overrides=LOSSY))
    EXACT.run_seeds(plan, [0, 1])
    start = time.perf_counter()
    EXACT.run_seeds(plan, list(seeds))
    return time.perf_counter() - start


def parallel_batched_rate(seeds: range, n_processes: int) -> float:
    """Runs per second of `n_processes` processes running `run_seeds` at
    once, each on `seeds`: the compute limit of that many cores under the
    machine's present load (the reference of the sweep's throughput)."""
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(n_processes, mp_context=context) as pool:
        list(pool.map(_batch_seconds, [range(1, 3)] * n_processes))         # imports and kernels
        start = time.perf_counter()
        list(pool.map(_batch_seconds, [seeds] * n_processes))
        return n_processes * len(seeds) / (time.perf_counter() - start)


def sweep_seconds(client, n_seeds: int, folder: Path) -> float:
    """Wall time of a sweep of `n_seeds` seeds on `client` (no pictures)."""
    items = [f"{k}={v}" for k, v in LOSSY.items()] + [f"communication.seed=1:{n_seeds}:1"]
    start = time.perf_counter()
    summary = run_sweep(PAPER, parse_axes(items), folder, client=client, plots=False, progress=False)
    seconds = time.perf_counter() - start
    assert summary.ran == n_seeds, summary
    return seconds


def marginal_rate(n_workers: int, sizes: tuple[int, int], scratch: Path) -> dict:
    """(N2 − N1) / (T2 − T1) of two sweeps on one local cluster."""
    with dask_client(n_workers=n_workers, dashboard=False) as client:
        # The workers' imports and kernels: chunks of 2 seeds, batched as the measured ones.
        sweep_seconds(client, 2 * CHUNKS_PER_WORKER * n_workers, scratch / "warm")
        t1 = sweep_seconds(client, sizes[0], scratch / "small")
        t2 = sweep_seconds(client, sizes[1], scratch / "large")
    return {"n1": sizes[0], "t1_s": t1, "n2": sizes[1], "t2_s": t2,
            "runs_per_s": (sizes[1] - sizes[0]) / (t2 - t1)}


def grid_seconds(folder: Path, *, n_workers: int, cached_from: Path | None) -> float:
    """The README grid through the command line (cluster start included)."""
    folder.mkdir(parents=True)
    if cached_from is not None:
        for name in ("certificates.json", "margins.json"):
            if (cached_from / name).is_file():
                shutil.copy(cached_from / name, folder / name)
    command = [str(Path(sys.executable).parent / "drakesync"), "sweep", str(PAPER), "--out", str(folder),
               "--workers", str(n_workers)]
    for item in GRID:
        command += ["--set", item]
    start = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def measure(*, quick: bool, grid: bool, n_workers: int) -> dict:
    """Every row (module doc), as a dict."""
    seeds = range(1, 21 if quick else 201)
    sizes = (20, 60) if quick else (400, 2400)
    load = os.getloadavg()
    rows = {"single_point_runs_per_s": single_point_rate(range(1, 6 if quick else 51)),
            "batched_runs_per_s": batched_rate(seeds),
            "parallel_batched_runs_per_s": parallel_batched_rate(seeds, n_workers)}
    with tempfile.TemporaryDirectory() as scratch:
        rows["sweep"] = marginal_rate(n_workers, sizes, Path(scratch))
        if grid:
            computed = Path(scratch) / "grid-computed"
            rows["grid_certificate_computed_s"] = grid_seconds(computed, n_workers=n_workers,
                                                               cached_from=None)
            rows["grid_certificate_cached_s"] = grid_seconds(Path(scratch) / "grid-cached",
                                                             n_workers=n_workers, cached_from=computed)
            rows["grid_runs"] = len(read_csv(computed / "sweep.csv"))
    rows["load_average_before"] = list(load)
    rows["load_average_after"] = list(os.getloadavg())
    rows["cores"] = len(os.sched_getaffinity(0))
    return rows


def table(rows: dict, *, n_workers: int) -> str:
    sweep = rows["sweep"]
    lines = ["| row | runs/s |", "| --- | ---: |",
             f"| single-point path, 1 core | {rows['single_point_runs_per_s']:.0f} |",
             f"| batched engine, 1 core | {rows['batched_runs_per_s']:.0f} |",
             f"| batched engine, {n_workers} processes at once (compute limit) |"
             f" {rows['parallel_batched_runs_per_s']:.0f} |",
             f"| sweep marginal, {n_workers} workers ({sweep['n1']} → {sweep['n2']} seeds:"
             f" {sweep['t1_s']:.1f} s → {sweep['t2_s']:.1f} s) | {sweep['runs_per_s']:.0f} |"]
    if "grid_certificate_cached_s" in rows:
        computed, cached = rows["grid_certificate_computed_s"], rows["grid_certificate_cached_s"]
        lines += ["", f"README grid ({rows['grid_runs']} runs): {computed:.1f} s with the certificate"
                      f" computed, {cached:.1f} s with it cached"]
    before, after = rows["load_average_before"], rows["load_average_after"]
    lines += ["", f"load average {before[0]:.1f} before, {after[0]:.1f} after ({rows['cores']} cores)"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (the test suite)")
    parser.add_argument("--grid", action="store_true", help="also the README's 3200-run grid (minutes)")
    parser.add_argument("--workers", type=int, default=2, help="local cluster workers (default 2)")
    parser.add_argument("--out", type=Path, default=HERE, help="folder of monte_carlo.json")
    args = parser.parse_args(argv)
    rows = measure(quick=args.quick, grid=args.grid, n_workers=args.workers)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "monte_carlo.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(table(rows, n_workers=args.workers))
    return rows


if __name__ == "__main__":
    main()
