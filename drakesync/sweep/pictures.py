"""A sweep's pictures: a heat map of the final synchronisation error over
two swept keys (DIR/sync_error_heatmap.png) or a line plot over one
(DIR/sync_error.png), with the exact delay margin τ* over it where one key
is `communication.delay` (cached in DIR/margins.json).  A Monte Carlo sweep
(over `communication.seed`) gets the fraction of seeds converged instead
(`plot_monte_carlo`: DIR/fraction_converged.png, or
DIR/fraction_converged_heatmap.png over two other keys).
"""

from __future__ import annotations

import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LogNorm  # noqa: E402

from drakesync.analysis.margins import ExtraAgeCache, MarginCache, age_scenario, zero_delay  # noqa: E402
from drakesync.analysis.varying import schedule_extra_periods  # noqa: E402
from drakesync.plots import save_figure  # noqa: E402
from drakesync.results import RunStatus  # noqa: E402
from drakesync.sweep.grid import Axis, Point, format_value, scenario_digest, value_key  # noqa: E402
from drakesync.sweep.summary import SEED, GroupStats, other_axes  # noqa: E402

logger = logging.getLogger(__name__)

DELAY = "communication.delay"
HEATMAP_NAME = "sync_error_heatmap.png"
LINE_NAME = "sync_error.png"
MARGINS_NAME = "margins.json"
NOT_RUN = "missing"              # a grid point with no record yet (not a RunStatus)
NOT_A_RESULT = (RunStatus.FAILED, NOT_RUN)
# Units of the swept keys that have one (axis labels).
UNITS = {"communication.delay": "s", "communication.period": "s", "gains.lambda": "1/s",
         "gains.kp": "1/s²", "gains.kd": "1/s", "simulation.duration": "s",
         "trajectory.amplitude": "rad", "trajectory.frequency": "rad/s"}
MARK_STYLES = {RunStatus.DIVERGED: dict(marker="x", color="red", s=60, label="diverged"),
               RunStatus.FAILED: dict(marker="s", facecolors="none", edgecolors="black", s=60,
                                      label="failed"),
               NOT_RUN: dict(marker=".", color="black", s=20, label="not run")}
MARGIN_LABEL = "exact delay margin τ* (linearised, continuous-delay model)"


def _label_grid_axes(ax, ax_x, ax_y, xs, xlabels, ys, ylabels, *, legend: dict) -> None:
    """Axis labels of a two-key picture, category ticks where an axis is
    not numeric (labels given), and the legend (`legend`: its options)
    where anything is labelled."""
    ax.set_xlabel(_axis_label(ax_x.path))
    ax.set_ylabel(_axis_label(ax_y.path))
    if xlabels is not None:
        ax.set_xticks(xs, xlabels)
    if ylabels is not None:
        ax.set_yticks(ys, ylabels)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**legend)


def _axis_label(path: str) -> str:
    return f"{path} ({UNITS[path]})" if path in UNITS else path


def _numeric(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def cell_edges(values: list[float], *, floor: float | None = None) -> np.ndarray:
    """Edges (len(values) + 1) of cells centred on sorted `values`: halfway
    between neighbours, the outer ones as far out as the inner, none below
    `floor`."""
    v = np.asarray(values, dtype=float)
    if len(v) == 1:
        edges = np.array([v[0] - 0.5, v[0] + 0.5])
    else:
        mid = 0.5 * (v[1:] + v[:-1])
        edges = np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])
    return edges if floor is None else np.maximum(edges, floor)


def _positions(axis: Axis):
    """(order of the values, plot coordinates in that order, cell edges,
    tick labels or None): numeric axes at their values (cells not below 0
    where no value is: a delay axis does not run below zero), others at
    indices."""
    if _numeric(axis.values):
        order = np.argsort([float(v) for v in axis.values])
        values = [float(axis.values[k]) for k in order]
        return order, values, cell_edges(values, floor=0.0 if values[0] >= 0 else None), None
    order = np.arange(len(axis.values))
    indices = [float(k) for k in order]
    return order, indices, cell_edges(indices), [format_value(v) for v in axis.values]


def _status(docs: dict, point: Point) -> str:
    return docs.get(point.index, {}).get("status", NOT_RUN)


def _final(docs: dict, point: Point, key: str) -> float:
    """A point's final error (rad), NaN where it has none."""
    if _status(docs, point) in NOT_A_RESULT:
        return np.nan
    return float(docs[point.index].get(key) or np.nan)


def _margins(cache: MarginCache | None, points: list[Point], other: str | None) -> dict | None:
    """τ* per value of the `other` swept key (keys: `value_key`; one entry
    keyed None without other key); None where there is no curve to draw."""
    if cache is None:
        return None
    if any(p.scenario.communication.link_delays is not None for p in points):
        logger.info("note: no delay margin curve (per-link delays are set)")
        return None
    scenarios = {}
    for point in points:
        key = None if other is None else value_key(point.values[other])
        if key not in scenarios:
            base = zero_delay(point.scenario)
            scenarios[key] = (scenario_digest(base), base)
    try:
        return cache.margins(scenarios)
    except Exception as e:
        logger.warning("no delay margin curve (%s: %s)", type(e).__name__, " ".join(str(e).split()))
        return None


def plot_sweep(points: list[Point], docs: dict, axes: list[Axis], out_dir: Path, *,
               margin: bool = True) -> list[Path]:
    """A heat map (two swept axes) or a line plot (one) of the final
    synchronisation error, from the points' metrics documents `docs` (by
    point index); nothing for more axes.  Returns the PNGs written."""
    swept = [a for a in axes if len(a.values) > 1]
    if len(swept) not in (1, 2):
        if len(swept) > 2:
            logger.info("note: no picture for a %d-parameter sweep (one or two only)", len(swept))
        return []
    cache = MarginCache(out_dir / MARGINS_NAME) if margin else None
    if len(swept) == 2:
        path = _plot_heatmap(points, docs, swept, out_dir / HEATMAP_NAME, cache)
    else:
        path = _plot_line(points, docs, swept[0], out_dir / LINE_NAME, cache)
    logger.info("wrote %s", path)
    return [path]


def _cells(points, docs, ax_x: Axis, ax_y: Axis, xs, ys, ox, oy):
    """The (rows, columns) final synchronisation errors and the positions of
    the points marked diverged, failed or not run."""
    col = {value_key(ax_x.values[k]): c for c, k in enumerate(ox)}
    row = {value_key(ax_y.values[k]): r for r, k in enumerate(oy)}
    z = np.full((len(ys), len(xs)), np.nan)
    marks = {status: [] for status in MARK_STYLES}
    for p in points:
        r, c = row[value_key(p.values[ax_y.path])], col[value_key(p.values[ax_x.path])]
        status, value = _status(docs, p), _final(docs, p, "final_sync_error")
        if status in marks:
            marks[status].append((xs[c], ys[r]))
        elif np.isfinite(value):
            z[r, c] = value if np.isnan(z[r, c]) else max(z[r, c], value)
    return z, marks


def _draw_cells(fig, ax, xe, ye, z) -> None:
    positive = z[np.isfinite(z) & (z > 0)]
    if not positive.size:
        ax.pcolormesh(xe, ye, np.ma.masked_all(z.shape), shading="flat")
        return
    lo, hi = positive.min(), positive.max()
    hi = hi if hi > lo else lo * 10
    masked = np.ma.masked_invalid(np.where(np.isfinite(z) & (z <= 0), lo, z))
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.85")
    mesh = ax.pcolormesh(xe, ye, masked, norm=LogNorm(lo, hi), cmap=cmap, shading="flat")
    fig.colorbar(mesh, ax=ax, label="final synchronisation error (rad, log scale)")


def _draw_margin_curve(ax, points, ax_x: Axis, ax_y: Axis, cache) -> None:
    """τ* over the other key, where one of the two keys is a numeric delay."""
    if DELAY not in (ax_x.path, ax_y.path):
        return
    delay_horizontal = ax_x.path == DELAY
    other = ax_y if delay_horizontal else ax_x
    if not _numeric((ax_x if delay_horizontal else ax_y).values):
        return
    margins = _margins(cache, points, other.path)
    if margins:
        _draw_boundary_curve(ax, margins, other, horizontal=delay_horizontal, label=MARGIN_LABEL)


def _draw_boundary_curve(ax, boundary: dict, other: Axis, *, horizontal: bool, label: str,
                         color: str = "w") -> None:
    """A boundary (`boundary`: value_key of the `other` key's value -> a
    coordinate on the other axis of the picture, None: no boundary) drawn
    over the `other` key: a line where it is numeric, a segment per cell
    where not; `horizontal`: the boundary's coordinate is x."""
    order, positions, _, _ = _positions(other)
    curve = [(positions[k], boundary.get(value_key(other.values[idx])))
             for k, idx in enumerate(order)]
    curve = [(o, b) for o, b in curve if b is not None]
    if not curve:
        return
    if _numeric(other.values):
        o, b = zip(*curve)
        xy = (b, o) if horizontal else (o, b)
        ax.plot(*xy, "--", color=color, lw=2, marker="o", ms=4, label=label, zorder=4)
        return
    for k, (o, b) in enumerate(curve):
        segment = ([b, b], [o - 0.5, o + 0.5])
        xy = segment if horizontal else segment[::-1]
        ax.plot(*xy, "--", color=color, lw=2, label=label if k == 0 else None, zorder=4)


def _plot_heatmap(points, docs, swept, path: Path, cache) -> Path:
    ax_x, ax_y = swept
    ox, xs, xe, xlabels = _positions(ax_x)
    oy, ys, ye, ylabels = _positions(ax_y)
    z, marks = _cells(points, docs, ax_x, ax_y, xs, ys, ox, oy)
    fig, ax = plt.subplots(figsize=(8.0, 5.5))
    _draw_cells(fig, ax, xe, ye, z)
    for status, style in MARK_STYLES.items():
        if marks[status]:
            ax.scatter(*zip(*marks[status]), zorder=3, **style)
    ax.set_xlim(xe[0], xe[-1])
    ax.set_ylim(ye[0], ye[-1])
    _draw_margin_curve(ax, points, ax_x, ax_y, cache)
    _label_grid_axes(ax, ax_x, ax_y, xs, xlabels, ys, ylabels,
                     legend=dict(loc="upper right", fontsize="small", framealpha=0.8))
    ax.set_title("final synchronisation error over the sweep")
    fig.tight_layout()
    return save_figure(fig, path)


def _plot_line(points, docs, axis: Axis, path: Path, cache) -> Path:
    order, xs, _, labels = _positions(axis)
    first = {}
    for p in points:
        first.setdefault(value_key(p.values[axis.path]), p)
    line = [first[value_key(axis.values[idx])] for idx in order]
    status = [_status(docs, p) for p in line]
    sync = np.array([_final(docs, p, "final_sync_error") for p in line])
    track = np.array([_final(docs, p, "final_tracking_error") for p in line])
    fig, ax = plt.subplots(figsize=(8.0, 4.5))
    ax.plot(xs, np.where(sync > 0, sync, np.nan), "o-", label="final synchronisation error")
    ax.plot(xs, np.where(track > 0, track, np.nan), "s--", alpha=0.7,
            label="final tracking error")
    div = [k for k, st in enumerate(status) if st == RunStatus.DIVERGED]
    if div:
        ax.scatter([xs[k] for k in div], [sync[k] if np.isfinite(sync[k]) and sync[k] > 0
                                          else np.nanmax(sync) for k in div],
                   marker="x", color="red", s=80, zorder=3, label="diverged")
    failed = [k for k, st in enumerate(status) if st == RunStatus.FAILED]
    for k in failed:
        ax.axvline(xs[k], color="black", ls=":", lw=1)
    if failed:
        ax.plot([], [], "k:", label="failed")
    if np.any(np.isfinite(sync) & (sync > 0)):
        ax.set_yscale("log")
    if axis.path == DELAY and _numeric(axis.values):
        found = _margins(cache, points[:1], None)
        tau = found.get(None) if found else None
        if tau is not None:
            ax.axvline(tau, color="red", ls="--", label=f"exact delay margin τ* = {tau:.3g} s")
    ax.set_xlabel(_axis_label(axis.path))
    ax.set_ylabel("error (rad)")
    if labels is not None:
        ax.set_xticks(xs, labels)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    ax.set_title("final errors over the sweep")
    fig.tight_layout()
    return save_figure(fig, path)


# ---------------------------------------------------------------------------
# Monte Carlo sweeps (over communication.seed): the fraction converged

JITTER = "communication.jitter"
FRACTION_NAME = "fraction_converged.png"
FRACTION_HEATMAP_NAME = "fraction_converged_heatmap.png"
CERTIFICATES_NAME = "certificates.json"     # cached largest certified extra ages E
# The analysis has no certificate for time-varying delays or packet loss yet:
# the pictures draw the constant-delay exact margin and say so.
BOUNDARY_LABEL = ("longest delay τ + J·h = τ* (constant continuous delay, exact margin, linearised;"
                  " not a certificate for varying delays or loss)")


def _longest_delay_boundary(cache, points: list[Point], key: str, other: str | None) -> dict | None:
    """Where the longest delay of a message, τ + J·h (uniform jitter 0…J
    periods of h), reaches the exact constant-delay margin τ*, on the `key`
    axis (a delay τ (s) or a jitter J (periods)), per value of the `other`
    key (value_key -> coordinate, None: stable for every delay); None where
    there is no margin."""
    margins = _margins(cache, points, other)
    if not margins:
        return None
    first: dict = {}
    for point in points:
        first.setdefault(None if other is None else value_key(point.values[other]), point)
    boundary = {}
    for k, tau in margins.items():
        comm = first[k].scenario.communication
        longest_jitter = len(comm.jitter or [1.0]) - 1
        if tau is None:
            boundary[k] = None
        elif key == DELAY:
            boundary[k] = tau - longest_jitter * comm.period
        else:
            boundary[k] = (tau - comm.delay) / comm.period
    return boundary


def _boundary_key(axis: Axis) -> bool:
    """Whether the constant-delay margin gives a line on this axis."""
    return axis.path in (DELAY, JITTER) and _numeric(axis.values)


def _runs_text(groups: list[GroupStats]) -> str:
    runs = sorted({g.runs for g in groups})
    return f"{runs[0]} seeds" if len(runs) == 1 else f"{runs[0]}–{runs[-1]} seeds"


def plot_monte_carlo(points: list[Point], groups: list[GroupStats], axes: list[Axis],
                     out_dir: Path, *, margin: bool = True, certificate: bool = True,
                     late: dict[int, int] | None = None) -> list[Path]:
    """The fraction converged of a Monte Carlo sweep (`groups` from
    `summary.summarize`) against the one other swept key, with its 95 %
    Wilson interval (DIR/fraction_converged.png), or as a heat map over two
    (DIR/fraction_converged_heatmap.png); nothing for none or more.  Where a
    key is the delay or the jitter, the line where the longest delay
    reaches the exact constant-delay margin τ* is drawn (`margin`), and
    `certificate`: the share of each point's seeds that the interval LMI
    certifies (`certified_shares`: covered by the certificate, not a bound
    on the fraction converged; E cached in DIR/certificates.json; `late`:
    the points' schedules' extra ages where known).  Returns the PNGs written."""
    swept = [a for a in other_axes(axes) if len(a.values) > 1]
    if len(swept) not in (1, 2):
        logger.info("note: no fraction-converged picture for %d swept keys besides %s"
                    " (one or two only)", len(swept), SEED)
        return []
    cache = MarginCache(out_dir / MARGINS_NAME) if margin else None
    shares = certified_shares(points, groups, out_dir, late=late) if certificate else None
    if len(swept) == 2:
        path = _plot_fraction_heatmap(points, groups, swept, out_dir / FRACTION_HEATMAP_NAME, cache,
                                      shares)
    else:
        path = _plot_fraction_line(points, groups, swept[0], out_dir / FRACTION_NAME, cache, shares)
    logger.info("wrote %s", path)
    return [path]


def _fractions(groups: list[GroupStats], axis: Axis, order) -> np.ndarray:
    """(len(order), 3): fraction converged and its Wilson interval per value
    of `axis` in `order` (NaN where a value has no run)."""
    by_value = {value_key(g.values[axis.path]): g for g in groups}
    rows = []
    for idx in order:
        g = by_value[value_key(axis.values[idx])]
        rows.append([np.nan if v is None else v
                     for v in (g.fraction_converged, g.fraction_low, g.fraction_high)])
    return np.array(rows, dtype=float)


def _draw_line_boundary(ax, points, axis: Axis, cache, xs) -> None:
    if not _boundary_key(axis):
        if cache is not None:
            logger.info("note: no certificate line for %s (none for packet loss yet)", axis.path)
        return
    found = _longest_delay_boundary(cache, points, axis.path, None) if cache else None
    if not found:
        return
    b = found.get(None)
    unit = "s" if axis.path == DELAY else "periods"
    if b is None:
        ax.plot([], [], " ", label="stable for every constant delay (no finite τ*)")
    elif min(xs) - 0.5 <= b <= max(xs) + 0.5 or len(xs) == 1:
        ax.axvline(b, color="red", ls="--", label=f"{BOUNDARY_LABEL}: {b:.3g} {unit}")
    else:
        ax.plot([], [], " ", label=f"{BOUNDARY_LABEL}: at {b:.3g} {unit}, off the plot")


def _certificate_label(shares) -> str:
    extras = sorted({e for e, _ in shares if e is not None})
    ages = "/".join(map(str, extras)) or "none"
    return (f"covered share of seeds (c): schedules with ages ≤ delay + {ages} periods, where the interval"
            " LMI certifies the nominal loop exponentially stable (not a bound on the fraction converged)")


def _plot_fraction_line(points, groups, axis: Axis, path: Path, cache, shares) -> Path:
    order, xs, _, labels = _positions(axis)
    f, low, high = _fractions(groups, axis, order).T
    fig, ax = plt.subplots(figsize=(8.0, 4.5))
    ax.errorbar(xs, f, yerr=[f - low, high - f], fmt="o-", capsize=4,
                label="fraction converged (95 % Wilson interval)")
    if shares is not None:
        index = {value_key(g.values[axis.path]): k for k, g in enumerate(groups)}
        certified = [shares[index[value_key(axis.values[k])]][1] for k in order]
        ax.plot(xs, [np.nan if c is None else c for c in certified], "v:", color="green",
                label=_certificate_label(shares))
    _draw_line_boundary(ax, points, axis, cache, xs)
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel(_axis_label(axis.path))
    ax.set_ylabel("fraction of seeds converged")
    if labels is not None:
        ax.set_xticks(xs, labels)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="x-small", loc="lower left")
    ax.set_title(f"Monte Carlo: fraction converged ({_runs_text(groups)} per point)")
    fig.tight_layout()
    return save_figure(fig, path)


def _fraction_cells(groups, ax_x: Axis, ax_y: Axis, ox, oy) -> np.ndarray:
    """The (rows, columns) fractions converged (NaN: no run)."""
    col = {value_key(ax_x.values[k]): c for c, k in enumerate(ox)}
    row = {value_key(ax_y.values[k]): r for r, k in enumerate(oy)}
    z = np.full((len(oy), len(ox)), np.nan)
    for g in groups:
        if g.fraction_converged is not None:
            z[row[value_key(g.values[ax_y.path])], col[value_key(g.values[ax_x.path])]] = \
                g.fraction_converged
    return z


def _cell_texts(groups, shares, ax_x: Axis, ax_y: Axis, ox, oy) -> dict:
    """(row, column) -> the cell's text: the fraction converged, and below
    it the certified share where there is one."""
    col = {value_key(ax_x.values[k]): c for c, k in enumerate(ox)}
    row = {value_key(ax_y.values[k]): r for r, k in enumerate(oy)}
    texts = {}
    for k, g in enumerate(groups):
        if g.fraction_converged is None:
            continue
        text = f"{g.fraction_converged:.2f}"
        if shares is not None and shares[k][1] is not None:
            text += f"\nc {shares[k][1]:.2f}"
        texts[row[value_key(g.values[ax_y.path])], col[value_key(g.values[ax_x.path])]] = text
    return texts


def _plot_fraction_heatmap(points, groups, swept, path: Path, cache, shares) -> Path:
    ax_x, ax_y = swept
    ox, xs, xe, xlabels = _positions(ax_x)
    oy, ys, ye, ylabels = _positions(ax_y)
    z = _fraction_cells(groups, ax_x, ax_y, ox, oy)
    fig, ax = plt.subplots(figsize=(8.0, 5.5))
    cmap = plt.get_cmap("RdYlGn").with_extremes(bad="0.85")
    mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(z), vmin=0.0, vmax=1.0, cmap=cmap,
                         shading="flat")
    fig.colorbar(mesh, ax=ax, label="fraction of seeds converged")
    if z.size <= 150:
        for (r, c), text in _cell_texts(groups, shares, ax_x, ax_y, ox, oy).items():
            ax.text(0.5 * (xe[c] + xe[c + 1]), 0.5 * (ye[r] + ye[r + 1]), text, ha="center",
                    va="center", fontsize=8)
        if shares is not None:
            ax.plot([], [], " ", label=_certificate_label(shares))
    ax.set_xlim(xe[0], xe[-1])
    ax.set_ylim(ye[0], ye[-1])
    for key_axis, other, horizontal in ((ax_x, ax_y, True), (ax_y, ax_x, False)):
        if cache is not None and _boundary_key(key_axis):
            found = _longest_delay_boundary(cache, points, key_axis.path, other.path)
            edges = xe if horizontal else ye
            found = {k: b for k, b in (found or {}).items()
                     if b is not None and edges[0] <= b <= edges[-1]}
            if found:
                _draw_boundary_curve(ax, found, other, horizontal=horizontal,
                                     label=BOUNDARY_LABEL, color="k")
            break
    _label_grid_axes(ax, ax_x, ax_y, xs, xlabels, ys, ylabels,
                     legend=dict(loc="upper center", bbox_to_anchor=(0.5, -0.12), fontsize="x-small"))
    ax.set_title(f"Monte Carlo: fraction converged ({_runs_text(groups)} per cell)")
    fig.tight_layout()
    return save_figure(fig, path)


def certified_shares(points: list[Point], groups: list[GroupStats], out_dir: Path, *,
                     late: dict[int, int] | None = None) -> list:
    """Per group: (E, share of its seeds whose drawn schedules never age a
    message more than E periods beyond its link's delay), E the largest
    extra age the interval LMI certifies (`analysis.varying`, cached in
    DIR/certificates.json): for each such schedule the nominal loop is
    exponentially stable.  Not a bound on the fraction converged (the
    `local` model's forcing q_d(t) − q_d(t − τ) never vanishes) nor a
    certificate for the loss rate.  (None, None) where nothing is certified
    or a run is not scheduled by the seed.  `late`: the largest extra age
    of each point's schedule by point index, where the sweep's workers
    recorded it (else drawn again here, about 30 ms a seed)."""
    members: dict[str, list[Point]] = {}
    for point in points:
        members.setdefault(value_key({k: point.values[k] for k in groups[0].values}), []).append(point)
    cache = ExtraAgeCache(out_dir / CERTIFICATES_NAME)
    late = late or {}
    shares = []
    for group in groups:
        seeds = members[value_key(group.values)]
        first = seeds[0].scenario
        extra = cache.largest(scenario_digest(age_scenario(first)), first)
        if extra is None or first.communication.schedule is not None:
            shares.append((extra, None))
            continue
        within = [(late[p.index] if p.index in late else schedule_extra_periods(p.scenario)) <= extra
                  for p in seeds]
        shares.append((extra, float(np.mean(within))))
    return shares
