"""Pictures of runs, like the paper's figures 4-11 (PNG, matplotlib Agg).

`plot_result(result, out_dir)` writes `joints.png` (every robot's joint
positions against q_d, one panel per joint; figures 4 and 7-9),
`tracking_errors.png` (q_i − q_d, figure 5) and `sync_errors.png`
(q_i − q_j, figure 6); `plot_compare_delays(results, path)` overlays the
synchronisation errors of several delays; `plot_delay_comparison` puts the
delay-free and a delayed run side by side above that overlay (figures
10-11).  Every robot keeps its colour (`arm.robot_color`, the same as in the
3-D scene); every figure has a title, axis labels with units and a legend,
and a fixed size in pixels (FIGSIZE × DPI, COMPARISON_FIGSIZE × DPI).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drakesync.network import robot_name  # noqa: E402
from drakesync.results import Result, atomic_write, sync_error  # noqa: E402
from drakesync.style import DELAY_COLORS, DESIRED_STYLE, DIVERGED_STYLE, PAIR_COLORS, robot_color  # noqa: E402

FIGSIZE = (8.0, 5.0)              # inches: 960 × 600 px at DPI
COMPARISON_FIGSIZE = (10.0, 7.0)  # inches: 1200 × 840 px at DPI
DPI = 120
PANEL_HEIGHT = 1.3                # inches per joint panel past FIGSIZE's height (6-7 joints)
LEGEND_EVERY_PANEL = 3            # more joints than this: the legend on the first panel only


def figure_pixels(figsize=FIGSIZE) -> tuple[int, int]:
    """(width, height) in pixels of a figure of `figsize` inches."""
    return int(round(figsize[0] * DPI)), int(round(figsize[1] * DPI))


def delay_label(result: Result) -> str:
    comm = result.scenario.communication
    if comm.link_delays is not None:
        return f"per-link delays, {comm.model} model"
    if comm.delay == 0:
        return "no delay"
    return f"τ = {comm.delay:g} s, {comm.model} model"


def save_figure(fig, path: Path) -> Path:
    """Writes a figure as PNG (DPI dots per inch), complete or not at all,
    and closes it."""
    path = Path(path)
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=DPI, format="png"))
    finally:
        plt.close(fig)
    return path


def _panels(n_joints: int, figsize=FIGSIZE):
    """One panel per joint, the figure taller than `figsize` where the
    panels need it."""
    figsize = (figsize[0], max(figsize[1], PANEL_HEIGHT * n_joints))
    fig, axes = plt.subplots(n_joints, 1, figsize=figsize, sharex=True, squeeze=False,
                             layout="constrained")
    return fig, axes[:, 0]


def _legend(ax, k: int, n_joints: int, **options) -> None:
    """Panel k's legend: on every panel of a few joints, on the first of many."""
    if k == 0 or n_joints <= LEGEND_EVERY_PANEL:
        ax.legend(fontsize="small", **options)


def _error_axes(ax, ylabel: str) -> None:
    ax.axhline(0.0, color="k", linewidth=0.6)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)


def _finish(fig, axes, path: Path, title: str, *, diverged_at: float | None = None) -> Path:
    """Time axis label under the last panel, the divergence time marked
    where the run diverged, the title, and save."""
    if diverged_at is not None:
        for ax in axes:
            ax.axvline(diverged_at, label=f"diverged at {diverged_at:.2f} s", **DIVERGED_STYLE)
        axes[0].legend(loc="best", fontsize="small", ncol=2)
    if len(axes) > LEGEND_EVERY_PANEL:          # many short panels: "joint k" above the quantity
        for ax in axes:
            ax.set_ylabel(ax.get_ylabel().replace(": ", "\n", 1))
    axes[-1].set_xlabel("time t (s)")
    fig.suptitle(title)
    return save_figure(fig, path)


def _joint_lines(ax, result: Result, k: int) -> None:
    for i in range(result.q.shape[1]):
        ax.plot(result.t, result.q[:, i, k], color=robot_color(i), label=robot_name(i))
    ax.plot(result.t, result.q_d[:, k], label="q_d (desired)", **DESIRED_STYLE)
    ax.grid(True, alpha=0.3)
    _legend(ax, k, result.q.shape[2], loc="best", ncol=2)


def plot_joints(result: Result, path: Path, *, title: str | None = None,
                ylim: tuple[float, float] | None = None) -> Path:
    """Joint positions of every robot against q_d, one panel per joint."""
    fig, axes = _panels(result.q.shape[2])
    for k, ax in enumerate(axes):
        _joint_lines(ax, result, k)
        ax.set_ylabel(f"joint {k + 1}: q (rad)")
        if ylim is not None:
            ax.set_ylim(*ylim)
    return _finish(fig, axes, path, title or f"{result.scenario.name}: joint positions and"
                   f" q_d ({delay_label(result)})", diverged_at=result.metrics.diverged_at_s)


def plot_tracking_errors(result: Result, path: Path, *, title: str | None = None) -> Path:
    """q_i − q_d of every robot, one panel per joint."""
    fig, axes = _panels(result.q.shape[2])
    err = result.q - result.q_d[:, None, :]
    for k, ax in enumerate(axes):
        for i in range(err.shape[1]):
            ax.plot(result.t, err[:, i, k], color=robot_color(i),
                    label=f"{robot_name(i)}: q{k + 1} − q_d{k + 1}")
        _error_axes(ax, f"joint {k + 1}: q_i − q_d (rad)")
        _legend(ax, k, len(axes), loc="upper right")
    return _finish(fig, axes, path, title or f"{result.scenario.name}: tracking (position)"
                   f" errors ({delay_label(result)})", diverged_at=result.metrics.diverged_at_s)


def plot_sync_errors(result: Result, path: Path, *, title: str | None = None) -> Path:
    """q_i − q_j for every pair of robots, one panel per joint."""
    fig, axes = _panels(result.q.shape[2])
    n_robots = result.q.shape[1]
    pairs = [(i, j) for i in range(n_robots) for j in range(i + 1, n_robots)]
    for k, ax in enumerate(axes):
        for n, (i, j) in enumerate(pairs):
            ax.plot(result.t, result.q[:, i, k] - result.q[:, j, k],
                    color=PAIR_COLORS[n % len(PAIR_COLORS)],
                    label=f"{robot_name(i)} − {robot_name(j)}")
        _error_axes(ax, f"joint {k + 1}: q_i − q_j (rad)")
        if len(pairs) <= 10:
            _legend(ax, k, len(axes), loc="upper right", ncol=2)
    return _finish(fig, axes, path, title or f"{result.scenario.name}: synchronisation"
                   f" errors ({delay_label(result)})", diverged_at=result.metrics.diverged_at_s)


def plot_result(result: Result, out_dir: str | Path) -> list[Path]:
    """The figures of one run, in out_dir: joints, tracking errors, and
    (with more than one robot) synchronisation errors."""
    out_dir = Path(out_dir)
    paths = [plot_joints(result, out_dir / "joints.png"),
             plot_tracking_errors(result, out_dir / "tracking_errors.png")]
    if result.q.shape[1] > 1:
        paths.append(plot_sync_errors(result, out_dir / "sync_errors.png"))
    return paths


def _delay_key(delay, result: Result) -> str:
    return f"τ = {delay:g} s" if delay is not None else delay_label(result)


def _sync_overlay(ax, results: dict[float, Result]) -> None:
    for n, (delay, result) in enumerate(sorted(results.items(), key=lambda kv: kv[0] or 0.0)):
        ax.semilogy(result.t, np.maximum(sync_error(result.q), 1e-16),
                    color=DELAY_COLORS[n % len(DELAY_COLORS)], label=_delay_key(delay, result))
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("max_ij |q_i − q_j| (rad)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper right", fontsize="small")


def plot_compare_delays(results: dict[float, Result], path: str | Path) -> Path:
    """max over pairs and joints of |q_i − q_j| against time for each delay
    (log scale)."""
    fig, ax = plt.subplots(figsize=FIGSIZE, layout="constrained")
    _sync_overlay(ax, results)
    any_result = next(iter(results.values()))
    ax.set_title(f"{any_result.scenario.name}: synchronisation error for several delays"
                 f" ({any_result.scenario.communication.model} model)")
    return save_figure(fig, Path(path))


def plot_delay_comparison(results: dict[float, Result], path: str | Path, *,
                          joint: int = 0) -> Path:
    """Figures 10-11: joint `joint` of every robot against q_d without delay
    (left) and with the largest delay (right), and below them the
    synchronisation error of every delay overlaid (log scale)."""
    delays = sorted(results)
    free, late = results[delays[0]], results[delays[-1]]
    fig = plt.figure(figsize=COMPARISON_FIGSIZE, layout="constrained")
    grid = fig.add_gridspec(2, 2, height_ratios=(1.0, 1.0))
    left = fig.add_subplot(grid[0, 0])
    right = fig.add_subplot(grid[0, 1], sharex=left, sharey=left)
    bottom = fig.add_subplot(grid[1, :])
    for ax, result, delay in ((left, free, delays[0]), (right, late, delays[-1])):
        _joint_lines(ax, result, joint)
        ax.set_title(f"joint {joint + 1}, {_delay_key(delay, result)}")
        ax.set_xlabel("time t (s)")
        ax.set_ylabel(f"q{joint + 1} (rad)")
    _sync_overlay(bottom, results)
    bottom.set_title("synchronisation error (max over pairs and joints) for every delay")
    fig.suptitle(f"Figures 10-11 analogue: delay-free against delayed"
                 f" ({free.scenario.name}, {late.scenario.communication.model} delay model)")
    return save_figure(fig, Path(path))


GRAPHVIZ_HINT = ("Graphviz `dot` not found: install it (Debian/Ubuntu: apt-get install graphviz)"
                 " to also get the .svg and .png pictures")


def render_dot(dot_path: str | Path, formats=("svg", "png"), *,
               timeout_s: float = 120.0) -> list[Path] | None:
    """Turns a Graphviz .dot file into pictures next to it (same stem) with
    Graphviz's `dot`; None when `dot` is not installed."""
    import shutil
    import subprocess
    dot = shutil.which("dot")
    if dot is None:
        return None
    dot_path = Path(dot_path)
    paths = []
    for fmt in formats:
        out = dot_path.with_suffix(f".{fmt}")
        subprocess.run([dot, f"-T{fmt}", str(dot_path), "-o", str(out)], check=True,
                       capture_output=True, timeout=timeout_s)
        paths.append(out)
    return paths
