"""The `drakesync` command line: one function per command.

A user mistake (`ScenarioError`, a bad option value, an output place that
cannot be written) prints one line, `drakesync: error: <file>: <key path>:
<what is wrong>`, and exits 2; `EXIT_STATUS` maps every error of
`drakesync.errors` to its exit status, in this one place.  A completed run
exits 0 whatever its status.  Ctrl-C exits 130 and SIGTERM 143, with one
line and no traceback, from the first instant of `main` (the modules a
command needs are imported inside it, under its signal handling); files
being written are removed, never left half written.  Messages go through
`logging` (`-q`: errors only, `-v`: debug).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import signal
import sys
import warnings
from pathlib import Path

# The analysis's eigenvalue problems and the engines' matrices are small:
# threaded BLAS only contends with the rest of the work (ring5's analysis:
# 84 s with threaded OpenBLAS on 2 cores, 43 s with one thread).  Set before
# NumPy is first imported; a user's own setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# Nothing heavier than the standard library here: the command's modules
# are imported inside `main`, where a signal ends the program in one line.
from drakesync.errors import DrakesyncError, ExportError, RunRefused, ScenarioError, UsageError  # noqa: E402

log = logging.getLogger("drakesync")

# Exit statuses, most specific class first.
EXIT_STATUS = ((RunRefused, 2), (ScenarioError, 2), (UsageError, 2), (ExportError, 1))
EXIT_INTERRUPTED = 130      # Ctrl-C (128 + SIGINT)
EXIT_TERMINATED = 143       # SIGTERM (128 + SIGTERM)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is so that cleanup runs as for
    Ctrl-C."""


def check_output_place(path, **options) -> Path:
    """`drakesync.results.check_output_place`, imported when first used."""
    from drakesync.results import check_output_place as check
    return check(path, **options)


def _delay_models() -> list[str]:
    from drakesync.scenario import DelayModel
    return [str(m) for m in DelayModel]


def _parse_value(text: str):
    """A `--set` value as YAML reads it (numbers, lists, words)."""
    from pydrake.common.yaml import yaml_load
    try:
        return yaml_load(data=f"value: {text}")["value"]
    except Exception:
        raise UsageError(f"cannot read value '{text}'") from None


def _parse_sets(items: list[str]) -> dict:
    overrides = {}
    for item in items or []:
        path, sep, value = item.partition("=")
        if not sep or not path:
            raise UsageError(f"--set {item}: expected PATH=VALUE, e.g. communication.delay=0.5")
        overrides[path.strip()] = _parse_value(value)
    return overrides


def _overrides(args) -> dict:
    """Scenario overrides from the common options."""
    overrides = _parse_sets(getattr(args, "set", None))
    for option, path in (("delay", "communication.delay"), ("duration", "simulation.duration"),
                         ("model", "communication.model"), ("engine", "simulation.engine"),
                         ("controller", "simulation.controller")):
        value = getattr(args, option, None)
        if value is not None:
            if path in overrides and overrides[path] != value:
                warnings.warn(f"--{option} {value} wins over --set {path}={overrides[path]}"
                              f" (both set {path})", stacklevel=2)
            overrides[path] = value
    return overrides


def _load(args, **extra):
    from drakesync.scenario import load_scenario
    return load_scenario(args.scenario, overrides={**_overrides(args), **extra})


def _parse_delays(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"--compare-delays {text}: expected numbers like 0,0.5,1") from None
    if not values:
        raise UsageError("--compare-delays: give at least one delay")
    return values


def cmd_simulate(args) -> int:
    """Runs a scenario, writes result.npz, metrics.json and plots."""
    scenario = _load(args)
    delays = _parse_delays(args.compare_delays) if args.compare_delays is not None else None
    out_dir = check_output_place(args.out or Path("results") / scenario.name, label="--out", folder=True)
    if args.animate:
        check_output_place(args.animate, label="--animate", folder=False)
    scenarios = {None: scenario}
    if delays:
        scenarios = {d: _load(args, **{"communication.delay": d}) for d in delays}
    from drakesync import plots
    from drakesync.results import replaced_folder, summary_line, write_result
    from drakesync.simulate import check_runnable, simulate
    plans = {delay: check_runnable(s) for delay, s in scenarios.items()}
    if args.animate and delays:
        raise UsageError("--animate records one run; leave out --compare-delays")
    from drakesync.scenario import warn_if_disconnected
    warn_if_disconnected(scenario)           # K and β are every compared run's
    with replaced_folder(out_dir) as staging:
        results = {}
        for delay, plan in plans.items():
            result = simulate(plan, progress=True)
            if args.animate:
                from drakesync.animation import write_animation_html
                write_animation_html(result, args.animate)
                print(f"wrote {args.animate} (open it in a browser; Open Controls -> Animations)")
            run_dir = staging if delay is None else staging / f"delay_{delay:g}"
            write_result(result, run_dir)
            if not args.no_plots:
                plots.plot_result(result, run_dir)
            results[delay] = result
            print(summary_line(result) if delay is None else f"τ = {delay:g} s: {summary_line(result)}")
        if delays and not args.no_plots:
            plots.plot_compare_delays(results, staging / "sync_errors_compare.png")
    if delays and not args.no_plots:
        print(f"wrote {out_dir / 'sync_errors_compare.png'}")
    print(f"results in {out_dir}/")
    return 0


def cmd_diagram(args) -> int:
    """Writes the Diagram's Graphviz text DIR/<scenario>.dot (and SVG, PNG)."""
    from drakesync.diagram import build_network, graphviz_text
    from drakesync.plots import GRAPHVIZ_HINT, render_dot
    from drakesync.results import atomic_write_text
    if args.depth < 0:
        raise UsageError(f"--depth {args.depth}: give a nesting depth of 0 or more")
    scenario = _load(args)
    out_dir = check_output_place(args.out, label="--out", folder=True)
    path = out_dir / f"{scenario.name}.dot"
    atomic_write_text(path, graphviz_text(build_network(scenario), max_depth=args.depth))
    print(f"wrote {path}")
    pictures = render_dot(path)
    for picture in pictures or []:
        print(f"wrote {picture}")
    if pictures is None:
        log.warning(GRAPHVIZ_HINT)
    return 0


def cmd_native_source(args) -> int:
    """Writes the native engine's generated C source DIR/<scenario>_native.c."""
    from drakesync.native import engine
    from drakesync.results import atomic_write_text
    scenario = _load(args)
    out_dir = check_output_place(args.out, label="-o", folder=True)
    source, _, _ = engine.generate_source(scenario)
    path = out_dir / f"{scenario.name}_native.c"
    atomic_write_text(path, source)
    print(f"wrote {path}")
    return 0


def cmd_figures(args) -> int:
    """Writes the README's figures (paper figures 4-11 and a 3-D still)."""
    from drakesync.figures import QUICK_DURATION_S, make_figures
    scenario = _load(args)
    check_output_place(args.out, label="--out", folder=True)
    duration = QUICK_DURATION_S if args.quick else None
    paths = make_figures(scenario, args.out, duration=duration, scene=not args.no_scene)
    for path in paths:
        print(f"wrote {path}")
    return 0


def cmd_analyze(args) -> int:
    """Prints the stability table; writes DIR/analysis.json and plots."""
    scenario = _load(args)
    from drakesync.analysis.report import analyze, format_table
    from drakesync.scenario import DelayModel
    out_dir = check_output_place(args.out or Path("results") / scenario.name / "analysis",
                                 label="--out", folder=True)
    models = (args.model,) if args.model else tuple(DelayModel)
    report = analyze(scenario, models=models, out_dir=out_dir, simulate_margin=not args.no_simulate)
    print(format_table(report))
    print(f"wrote {out_dir / 'analysis.json'} and plots in {out_dir}/")
    return 0


def cmd_export_fmu(args) -> int:
    """Builds the scenario's FMU (FMI 2.0 or 3.0 co-simulation)."""
    if args.robot is not None:
        return _export_robot_fmu(args)
    from drakesync.fmu.export import export_fmu
    default = f"{Path(args.scenario).stem}{'' if args.fmi == 2 else '3'}.fmu"
    output = check_output_place(args.output or default, folder=False, label="-o")
    if args.native and args.python:
        raise UsageError("--python: a native FMU runs no Python; leave out --python or --native")
    path = export_fmu(args.scenario, output, fmi=args.fmi, overrides=_overrides(args),
                      python_environment=args.python, native=args.native)
    kind = "native C core, no Python on the host" if args.native else "Drake Diagram in Python"
    print(f"wrote {path} (FMI {args.fmi}.0 co-simulation, {kind})")
    if args.reference:
        _write_reference(args, path)
    return 0


def _export_robot_fmu(args) -> int:
    """export-fmu --robot K: robot K alone, the part of export-ssp's archive
    (the native core, or with no --native its Drake Diagram)."""
    from drakesync.fmu.ssp import export_robot_fmu
    if args.fmi != 2 or args.python or args.reference:
        raise UsageError(f"--robot {args.robot}: a robot alone is an FMI 2 FMU without --python or"
                         " --reference (it needs the network's messages to step)")
    default = f"{Path(args.scenario).stem}_robot{args.robot}.fmu"
    output = check_output_place(args.output or default, folder=False, label="-o")
    path = export_robot_fmu(args.scenario, output, robot=args.robot, overrides=_overrides(args),
                            native=args.native)
    kind = "native C core" if args.native else "Drake Diagram in Python, drakesync bundled"
    print(f"wrote {path} (FMI 2.0 co-simulation, robot{args.robot} alone, {kind};"
          " its inputs are the network FMU's deliveries: fmu/README.md)")
    return 0


def _write_reference(args, fmu: Path) -> None:
    """export-fmu --reference DIR: the FMI compatibility-information files."""
    from drakesync.fmu.ssp.reference import write_reference
    folder = check_output_place(args.reference, folder=True, label="--reference")
    files = write_reference(args.scenario, folder, name=fmu.stem, native=args.native,
                            overrides=_overrides(args))
    print(f"wrote {', '.join(str(f) for f in files)}")


def _robot_and_reference_arguments(p: argparse.ArgumentParser) -> None:
    """export-fmu's --robot K and --reference DIR."""
    p.add_argument("--robot", type=int, metavar="K",
                   help="robot K alone, the FMU of robot K in export-ssp's archive (--native: its C core;"
                        " else its Drake Diagram, which needs Python with drake on the host)")
    p.add_argument("--reference", metavar="DIR",
                   help="also write NAME_ref.csv, NAME_ref.opt and ReadMe.txt (FMI reference results)"
                        " into DIR")


def _add_export_ssp(commands) -> None:
    """The export-ssp command."""
    p = commands.add_parser("export-ssp", help="export the network robot by robot as an SSP 1.0 archive")
    _scenario_arguments(p, run_options=False)
    p.add_argument("-o", "--output", help="SSP file (default <scenario>.ssp)")
    p.add_argument("--fmi", type=int, choices=[2, 3], default=2,
                   help="FMI version of its FMUs (default 2; FMPy's SSP runner and libcosim read only 2)")
    p.set_defaults(func=cmd_export_ssp)


def cmd_export_ssp(args) -> int:
    """Builds the scenario's network composed robot by robot as an SSP."""
    from drakesync.fmu.ssp import export_ssp
    output = check_output_place(args.output or f"{Path(args.scenario).stem}.ssp", folder=False, label="-o")
    path = export_ssp(args.scenario, output, overrides=_overrides(args), fmi=args.fmi)
    print(f"wrote {path} (SSP 1.0: one FMI {args.fmi}.0 FMU per robot, one for the network and one for the"
          " external torques; master step = h)")
    return 0


def cmd_sweep(args) -> int:
    """Runs a grid of scenarios on Dask, writes DIR/sweep.csv and pictures.
    Ctrl-C or SIGTERM: one line (points done; rerunning resumes; `main`
    prints it), exit 130 or 143."""
    from drakesync.sweep import parse_axes, run_sweep
    out_dir = check_output_place(args.out or Path("sweeps") / Path(args.scenario).stem,
                                 label="--out", folder=True)
    restart = {} if args.restart_after is None else {"restart_after": args.restart_after}
    summary = run_sweep(args.scenario, parse_axes(args.set), out_dir,
                        scheduler=args.scheduler, n_workers=args.workers, **restart,
                        keep_results=args.keep_results, plots=not args.no_plots,
                        margin=not args.no_margin)
    counts = ", ".join(f"{n} {status}" for status, n in sorted(summary.statuses.items()))
    written = [summary.csv_path] + ([summary.summary_path] if summary.summary_path else [])
    print(f"{summary.total} points ({counts}); wrote {' and '.join(map(str, written))}")
    return 0


def _scenario_arguments(parser: argparse.ArgumentParser, *, run_options: bool = True,
                        duration: bool = True) -> None:
    parser.add_argument("scenario", help="scenario YAML file")
    parser.add_argument("--set", action="append", metavar="PATH=VALUE",
                        help="override a scenario key, e.g. --set gains.lambda=1 (repeatable)")
    if run_options:
        parser.add_argument("--delay", type=float, help="communication.delay (s) on every link")
        if duration:
            parser.add_argument("--duration", type=float, help="simulation.duration (s)")
        parser.add_argument("--model", choices=_delay_models(), help="communication.model")


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: `drakesync simulate: error: ...`,
    with where to look for the usage, exit 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("drakesync")
    except PackageNotFoundError:        # run from a source tree without installing
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="drakesync",
        description="Delayed synchronisation of robot manipulator networks on Drake.")
    parser.add_argument("--version", action="version", version=f"drakesync {_version()}")
    verbosity = parser.add_mutually_exclusive_group()
    verbosity.add_argument("-q", "--quiet", action="store_true", help="print errors only")
    verbosity.add_argument("-v", "--verbose", action="store_true", help="print debug messages too")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                     parser_class=_Parser)
    parser.set_defaults(commands=commands.choices)

    for add in (_add_simulate, _add_diagram, _add_native_source, _add_figures, _add_analyze,
                _add_export_fmu, _add_export_ssp, _add_sweep):
        add(commands)
    return parser


def _add_simulate(commands) -> None:
    """The `simulate` command."""
    from drakesync.scenario import ControllerKind, Engine
    p = commands.add_parser("simulate", help="run a scenario")
    _scenario_arguments(p)
    p.add_argument("--engine", choices=[str(e) for e in Engine], help="simulation.engine")
    p.add_argument("--controller", choices=[str(c) for c in ControllerKind], help="simulation.controller")
    p.add_argument("--out", help="output folder (default results/<scenario name>/)")
    p.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    p.add_argument("--compare-delays", metavar="D1,D2,...",
                   help="run once per delay (s) and overlay the synchronisation errors")
    p.add_argument("--animate", metavar="HTML",
                   help="also record the run in Meshcat and write it as one self-contained"
                        " HTML file")
    p.set_defaults(func=cmd_simulate)


def _add_diagram(commands) -> None:
    """The `diagram` command."""
    p = commands.add_parser("diagram", help="write the Diagram's Graphviz picture")
    _scenario_arguments(p, duration=False)
    p.add_argument("--out", default="diagrams", help="output folder (default diagrams/)")
    p.add_argument("--depth", type=int, default=1, help="Graphviz nesting depth (default 1)")
    p.set_defaults(func=cmd_diagram)


def _add_native_source(commands) -> None:
    """The `native-source` command."""
    p = commands.add_parser("native-source", help="write the native engine's generated C source")
    _scenario_arguments(p, run_options=False)
    p.add_argument("-o", "--out", default=".", help="output folder (default .)")
    p.set_defaults(func=cmd_native_source)


def _add_figures(commands) -> None:
    """The `figures` command."""
    p = commands.add_parser("figures", help="write the README's figures (paper figs. 4-11)")
    p.add_argument("scenario", nargs="?", default="diagrams/paper.yaml",
                   help="scenario YAML file (default diagrams/paper.yaml)")
    p.add_argument("--set", action="append", metavar="PATH=VALUE",
                   help="override a scenario key (repeatable)")
    p.add_argument("--duration", type=float, help="simulation.duration (s) of every run")
    p.add_argument("--model", choices=_delay_models(), help="communication.model")
    p.add_argument("--out", default="docs/figures", help="output folder (default docs/figures)")
    p.add_argument("--quick", action="store_true",
                   help="short runs (2 s) to check the command, not for the README")
    p.add_argument("--no-scene", action="store_true",
                   help="skip the 3-D still frame (needs headless Chromium)")
    p.set_defaults(func=cmd_figures)


def _add_analyze(commands) -> None:
    """The `analyze` command."""
    p = commands.add_parser("analyze", help="delay margins: the paper's bounds, LMIs, exact")
    _scenario_arguments(p, run_options=False)
    p.add_argument("--model", choices=_delay_models(),
                   help="analyse one delay model (default: both)")
    p.add_argument("--out", help="output folder (default results/<scenario name>/analysis/)")
    p.add_argument("--no-simulate", action="store_true",
                   help="skip the simulated margin (bisection on simulation runs)")
    p.set_defaults(func=cmd_analyze)


def _add_export_fmu(commands) -> None:
    """The `export-fmu` command."""
    p = commands.add_parser("export-fmu", help="export the Diagram as an FMI co-simulation FMU")
    _scenario_arguments(p, run_options=False)
    p.add_argument("-o", "--output", help="FMU file (default <scenario>.fmu, <scenario>3.fmu for --fmi 3)")
    p.add_argument("--fmi", type=int, choices=[2, 3], default=2, help="FMI version (default 2)")
    p.add_argument("--python", metavar="ENV",
                   help="record this Python environment (folder or its python) in the FMU for C masters"
                        " (default: none; the host sets $DRAKESYNC_FMU_PYTHON)")
    p.add_argument("--native", action="store_true",
                   help="a self-contained FMU: the native engine's C with FMI glue, binary and sources"
                        " (needs a C compiler at export; the host needs nothing)")
    _robot_and_reference_arguments(p)
    p.set_defaults(func=cmd_export_fmu)


def _add_sweep(commands) -> None:
    """The `sweep` command."""
    p = commands.add_parser("sweep", help="run a delay × gain grid on Dask (README: Sweeps)")
    p.add_argument("scenario", help="scenario YAML file")
    p.add_argument("--set", action="append", metavar="PATH=VALUES",
                   help="a swept key path with a comma list (0,0.5,1) or start:stop:step"
                        " (0:2:0.1, stop included); several --set make the full grid")
    p.add_argument("--out", help="output folder (default sweeps/<scenario file name>/)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask scheduler, e.g. tcp://127.0.0.1:8786"
                        " (default: a local cluster)")
    p.add_argument("--workers", type=int, help="local cluster worker processes (default: one per core)")
    p.add_argument("--restart-after", type=int, metavar="RUNS",
                   help="restart each worker process after RUNS points on the Diagram engine"
                        " (default 20; the exact and native engines need no restarts)")
    p.add_argument("--keep-results", action="store_true",
                   help="also keep each point's result.npz and metrics.json (default: the metrics"
                        " only, in DIR/runs/chunk-*.parquet)")
    p.add_argument("--no-plots", action="store_true", help="write no PNG picture")
    p.add_argument("--no-margin", action="store_true",
                   help="do not draw the exact delay margin over the picture")
    p.set_defaults(func=cmd_sweep)


class _OneLineFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        message = " ".join(record.getMessage().split())
        if record.levelno == logging.INFO:
            return f"drakesync: {message}"
        return f"drakesync: {record.levelname.lower()}: {message}"


def _configure_logging(args) -> None:
    """One line per message on stderr: `drakesync: warning: ...`; Python
    warnings from library code go the same way."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_OneLineFormatter())
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(logging.ERROR if args.quiet else logging.DEBUG if args.verbose else logging.INFO)
    logging.getLogger("drake").setLevel(logging.WARNING)  # solver chatter (Clarabel)
    for noisy in ("distributed", "numba", "matplotlib", "PIL", "asyncio", "tornado", "bokeh", "fsspec"):
        logging.getLogger(noisy).setLevel(max(logging.WARNING, root.level))
    warnings.showwarning = _one_line_warning


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    log.warning(str(message))


def _exit_status(error: DrakesyncError) -> int:
    return next(status for kind, status in EXIT_STATUS if isinstance(error, kind))


class _Signals:
    """SIGINT and SIGTERM while `main` runs.  Before the command starts
    (`running` False: importing the libraries, reading the arguments,
    nothing written yet) the program ends at once with its one line: an
    interrupt inside the initialization of Drake's Python module would print
    Drake's own traceback.  Once running, the signal is raised where the
    program is (KeyboardInterrupt, Terminated for SIGTERM) so that cleanup
    runs, and kept in `received`, so that whatever it turns into on its way
    up (an ImportError from an interrupted import, a compiler that the same
    Ctrl-C stopped) still ends as that signal's exit.  A signal ignored when
    the program started (a background job's SIGINT) stays ignored; outside
    the main thread Python's own handling stays."""

    def __init__(self):
        self.received: list[int] = []
        self.running = False
        self._previous = {}

    def __enter__(self) -> _Signals:
        with contextlib.suppress(ValueError):           # not the main thread
            for signum in (signal.SIGINT, signal.SIGTERM):
                if signal.getsignal(signum) is not signal.SIG_IGN:
                    self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for signum, old in self._previous.items():
            signal.signal(signum, old)

    def _handle(self, signum, frame):
        self.received.append(signum)
        if not self.running:
            status, line = _stop_report(signum == signal.SIGTERM, "")
            os.write(2, f"{line}\n".encode())
            os._exit(status)
        raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


def _stop_report(terminated: bool, detail: str) -> tuple[int, str]:
    """(exit status, one line) of a command stopped by SIGTERM or Ctrl-C;
    `detail` the command's own account (a sweep's points done) or ''."""
    word = "terminated" if terminated else "interrupted"
    return (EXIT_TERMINATED if terminated else EXIT_INTERRUPTED,
            f"drakesync: {word}: {detail}" if detail else f"drakesync: {word}")


def _stopped(error: BaseException, received: list[int]) -> int | None:
    """The exit status of a command stopped by a signal (its one line
    printed), else None."""
    if not received and not isinstance(error, KeyboardInterrupt):
        return None
    terminated = received[0] == signal.SIGTERM if received else isinstance(error, Terminated)
    detail = str(error).removeprefix("interrupted: ") if isinstance(error, KeyboardInterrupt) else ""
    status, line = _stop_report(terminated, detail)
    print(line, file=sys.stderr)
    return status


def _parse(argv: list[str] | None) -> argparse.Namespace:
    """The arguments (importing the scenario module: NumPy, Drake)."""
    args, extra = build_parser().parse_known_args(argv)
    if extra:       # name the command whose options these are not
        args.commands[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    _configure_logging(args)
    return args


def main(argv: list[str] | None = None) -> int:
    with _Signals() as signals:
        args = _parse(argv)
        signals.running = True
        try:
            return args.func(args)
        except BaseException as error:
            status = _stopped(error, signals.received)
            if status is not None:
                return status
            if not isinstance(error, DrakesyncError):
                raise
            log.error(str(error))
            return _exit_status(error)


if __name__ == "__main__":
    sys.exit(main())
