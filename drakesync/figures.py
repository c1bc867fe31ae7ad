"""The README's figures: analogues of the paper's figures 4-11 and a still
frame of the 3-D scene, from one command (`drakesync figures`).

`make_figures(scenario, out_dir)` runs the scenario once per delay
(0, 0.5 and 1 s by default, the delays of the paper's figures 7-11), then
writes into out_dir:

    fig04_joints.png            no delay: q_i against q_d, per joint      (fig. 4)
    fig05_position_errors.png   no delay: q_i − q_d, per joint            (fig. 5)
    fig06_sync_errors.png       no delay: q_i − q_j, per joint            (fig. 6)
    fig07_joints_delay_0.png    q_i and q_d, τ = 0, common scale          (fig. 7)
    fig08_joints_delay_0.5.png  q_i and q_d, τ = 0.5 s                    (fig. 8)
    fig09_joints_delay_1.png    q_i and q_d, τ = 1 s                      (fig. 9)
    fig10_11_delays.png         τ = 0 and τ = 1 s side by side, and the
                                synchronisation errors of every delay     (figs. 10-11)
    scene.png                   the 3-D scene (headless Chromium) of the
                                middle delay's run at SCENE_TIME_S

Figures 7-9 share one y-axis range so that they compare at a glance.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from drakesync import plots
from drakesync.results import Result, summary_line
from drakesync.scenario import Scenario, with_overrides
from drakesync.simulate import simulate

logger = logging.getLogger(__name__)

PAPER_DELAYS = (0.0, 0.5, 1.0)
SCENE_TIME_S = 0.75
SCENE_SIZE = (1280, 720)
QUICK_DURATION_S = 2.0


def _delay_file(delay: float) -> str:
    return f"{delay:g}"


def run_delays(scenario: Scenario, delays=PAPER_DELAYS, *, duration: float | None = None,
               progress: bool = True) -> dict[float, Result]:
    """One run of `scenario` per delay (communication.delay on every link;
    a scenario's `communication.link_delays` give way to it)."""
    results = {}
    for delay in delays:
        overrides = {"communication.delay": float(delay)}
        if scenario.communication.link_delays is not None:
            overrides["communication.link_delays"] = None
        if duration is not None:
            overrides["simulation.duration"] = float(duration)
        result = simulate(with_overrides(scenario, overrides), progress=progress)
        logger.info("τ = %g s: %s", delay, summary_line(result))
        results[float(delay)] = result
    return results


def _common_ylim(results: dict[float, Result]) -> tuple[float, float]:
    finite = [r.q[np.isfinite(r.q)] for r in results.values()]
    values = np.concatenate([*finite, *(r.q_d.ravel() for r in results.values())])
    low, high = float(values.min()), float(values.max())
    pad = 0.05 * (high - low or 1.0)
    return low - pad, high + pad


def plot_paper_figures(results: dict[float, Result], out_dir: str | Path) -> list[Path]:
    """The PNGs of figures 4-11 from runs by delay (the smallest delay is the
    "delay-free" one; it should be 0)."""
    out_dir = Path(out_dir)
    delays = sorted(results)
    free = results[delays[0]]
    what = plots.delay_label(free)
    paths = [
        plots.plot_joints(free, out_dir / "fig04_joints.png",
                          title=f"Figure 4 analogue: synchronisation and tracking of q_d ({what})"),
        plots.plot_tracking_errors(free, out_dir / "fig05_position_errors.png",
                                   title=f"Figure 5 analogue: position errors q_i − q_d ({what})"),
        plots.plot_sync_errors(free, out_dir / "fig06_sync_errors.png",
                               title=f"Figure 6 analogue: synchronisation errors q_i − q_j"
                                     f" ({what})"),
    ]
    ylim = _common_ylim(results)
    for number, delay in zip((7, 8, 9), delays):
        result = results[delay]
        paths.append(plots.plot_joints(
            result, out_dir / f"fig{number:02d}_joints_delay_{_delay_file(delay)}.png",
            title=f"Figure {number} analogue: joint positions, {plots.delay_label(result)}",
            ylim=ylim))
    paths.append(plots.plot_delay_comparison(results, out_dir / "fig10_11_delays.png"))
    return paths


def render_scene(result: Result, png_path: str | Path, *, t: float = SCENE_TIME_S,
                 size=SCENE_SIZE) -> Path:
    """A still frame of the 3-D scene of `result` at time t, rendered by
    headless Chromium (raises animation.ChromiumMissing without one that
    renders: missing, hung or crashed)."""
    from drakesync.animation import screenshot, write_still_html
    png_path = Path(png_path)
    html = png_path.with_suffix(".html")
    try:
        write_still_html(result, html, t)
        return screenshot(html, png_path, size=size)
    finally:
        html.unlink(missing_ok=True)


def make_figures(scenario: Scenario, out_dir: str | Path, *, delays=PAPER_DELAYS,
                 duration: float | None = None, scene: bool = True,
                 progress: bool = True) -> list[Path]:
    """Runs the delays and writes every figure (see the module doc)."""
    from drakesync.animation import ChromiumMissing
    out_dir = Path(out_dir)
    results = run_delays(scenario, delays, duration=duration, progress=progress)
    paths = plot_paper_figures(results, out_dir)
    if scene:
        ordered = sorted(results)
        middle = results[ordered[len(ordered) // 2]]
        t = min(SCENE_TIME_S, float(middle.t[-1]))
        try:
            paths.append(render_scene(middle, out_dir / "scene.png", t=t))
        except ChromiumMissing as e:
            logger.warning("skipped scene.png: %s", e)
    return paths
