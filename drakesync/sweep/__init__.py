"""Parameter sweeps on Dask: `run_sweep(scenario_path, axes, out_dir, ...)`.

A sweep is the full grid of one or more axes (`--set PATH=VALUES`, any
scenario key path; `grid`).  Every grid point is validated on the client
before anything is submitted (a seed sweep: the scenario once per value of
the other keys, each seed as a value).  Points then run on Dask (`cluster`):
a `LocalCluster` of worker processes (one per core, one thread each) or an
existing cluster (a scheduler address), in chunks (`worker.run_chunk`: the
seeds of one value of the other keys in one engine call), on the engine
`drakesync.simulate.choose_engine` picks unless the scenario names one.  The
client records every chunk as it completes (`store`: a Parquet table per
chunk, failed.json, sweep.csv; resume per point) and draws the pictures
(`pictures`); a sweep over `communication.seed` also gets its Monte Carlo
statistics (`summary`: summary.csv, the fraction converged).  A script
that runs a sweep on a local cluster must do so under
`if __name__ == "__main__":`.
"""

from drakesync.sweep.cluster import dashboard_link, dask_client
from drakesync.sweep.grid import Axis, Point, format_value, make_grid, parse_axes, parse_axis, point_name
from drakesync.sweep.pictures import cell_edges, plot_monte_carlo, plot_sweep
from drakesync.sweep.runner import DEFAULT_RESTART_AFTER, SweepInterrupted, SweepSummary, run_sweep
from drakesync.sweep.store import CSV_NAME, RUNS_DIR, read_csv
from drakesync.sweep.summary import SUMMARY_NAME, GroupStats, summarize, wilson_interval, write_summary
from drakesync.sweep.worker import KEY_PREFIX, RESTART_EVENT, Chunk, Fault, RestartAfterRuns, run_chunk

__all__ = ["Axis", "Point", "Fault", "SweepSummary", "SweepInterrupted", "parse_axis",
           "parse_axes", "make_grid", "point_name", "format_value", "run_chunk", "Chunk", "run_sweep",
           "dask_client", "dashboard_link", "read_csv", "plot_sweep", "cell_edges",
           "RestartAfterRuns", "CSV_NAME", "RUNS_DIR", "KEY_PREFIX", "RESTART_EVENT",
           "DEFAULT_RESTART_AFTER", "plot_monte_carlo", "summarize", "wilson_interval",
           "write_summary", "GroupStats", "SUMMARY_NAME"]
