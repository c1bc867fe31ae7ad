"""Pictures of the stability report (matplotlib, Agg backend).

- `rightmost.png`: the rightmost characteristic root's real part (1/s)
  against the delay τ (s), one panel per delay model, with the paper's
  bound (45), the printed LMI (41), the Jensen LMI, the exact margin of the
  continuous-delay model and the sampled loop's last stable delay (the
  loop the engines run: `sampled.py`).
- `stability_chart.png`: the (Λ, τ) plane for the scenario's other gains:
  the continuous-delay model's exact margin τ*(Λ) per delay model (the
  sampled loop's lies up to a few periods below), the region below it shaded (stable),
  the Λ where the loop is stable for every delay hatched over the whole
  height (no margin line there), and (45).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from drakesync.analysis import spectral
from drakesync.analysis.linear_model import distinct_joints, joint_systems
from drakesync.analysis.margins import exact_margin
from drakesync.network import Network
from drakesync.plots import save_figure
from drakesync.scenario import Scenario, with_overrides

logger = logging.getLogger(__name__)

CHART_LAMBDAS = np.linspace(0.25, 4.0, 16)   # Λ grid of the stability chart, 1/s
CHART_BUDGET_S = 120.0                       # the longest a curve of the chart may take (per model)
CURVE_POINTS = 40                            # delays per rightmost-root curve
CURVE_NODES = 16                             # collocation nodes per rightmost root of a curve
EXACT_MARK = "exact margin (continuous delays)"
SAMPLED_MARK = "sampled loop: last stable delay"


def _marks(r: dict) -> list[tuple[str, float | None, str]]:
    """(name, delay (s) or None, colour) of each bound drawn; the paper's
    bounds left out where not applicable (a directed graph)."""
    marks = [("eq. (45)", r["eq45"], "tab:orange"), ("printed LMI (41)", r["printed_lmi"], "tab:red"),
             ("Jensen LMI", r["jensen_lmi"], "tab:green"), (EXACT_MARK, r["exact"], "black"),
             (SAMPLED_MARK, r["sampled"], "tab:purple")]
    return [(name, entry["tau"], color) for name, entry, color in marks
            if entry.get("applicable") is not False]


def rightmost_plot(scenario: Scenario, report: dict, path: Path) -> None:
    models = list(report["models"])
    fig, axes = plt.subplots(1, len(models), figsize=(6 * len(models), 4), squeeze=False)
    for ax, model in zip(axes[0], models):
        r = report["models"][model]
        net = Network.from_scenario(with_overrides(scenario, {"communication.model": model}))
        systems = joint_systems(net, model=model)
        exact = r["exact"]["tau"]
        tau_end = 2.0 * exact if exact else 5.0
        taus = np.linspace(0.0, tau_end, CURVE_POINTS)
        for group in distinct_joints(systems):
            alpha = [spectral.spectral_abscissa(systems[group[0]], t, nodes=CURVE_NODES) for t in taus]
            ax.plot(taus, alpha, label=f"joint {', '.join(str(k + 1) for k in group)}")
        ax.axhline(0.0, color="grey", lw=0.8)
        for k, (name, tau, color) in enumerate(_marks(r)):
            if tau is None:
                none = "stable for every delay" if name in (EXACT_MARK, SAMPLED_MARK) else "none"
                ax.plot([], [], color=color, ls=":", label=f"{name}: {none}")
            elif tau <= tau_end:
                ax.axvline(tau, color=color, ls="--", lw=1.2, label=f"{name}: {tau:.3f} s")
            else:  # listed, with an arrow at the right edge
                y = 0.95 - 0.06 * k
                ax.annotate("", xy=(1.0, y), xycoords="axes fraction", xytext=(0.93, y),
                            arrowprops={"arrowstyle": "->", "color": color})
                ax.plot([], [], color=color, ls="--", label=f"{name}: {tau:.3f} s (→ off the plot)")
        ax.set_xlabel("delay τ [s]")
        ax.set_ylabel("rightmost root real part [1/s]")
        ax.set_title(f"{report['scenario']}, delay model '{model}'")
        ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


def _chart_margins(scenario: Scenario, model: str) -> np.ndarray | None:
    """The exact margin τ* (s) of the continuous-delay model at each Λ of
    CHART_LAMBDAS (crossing search and Laplacian modes, the smaller); NaN
    where the loop is stable for every delay.  None (logged) where the
    first Λ's time says the whole curve would take over CHART_BUDGET_S."""
    margins = []
    start = time.perf_counter()
    for lam in CHART_LAMBDAS:
        net = Network.from_scenario(with_overrides(scenario, {"communication.model": model,
                                                              "gains.lambda": float(lam)}))
        tau = exact_margin(joint_systems(net, model=model), laplacian=net.Kc, collocation=False)["tau"]
        margins.append(np.nan if tau is None else tau)
        expected = (time.perf_counter() - start) * len(CHART_LAMBDAS)
        if len(margins) == 1 and expected > CHART_BUDGET_S:
            logger.info(f"plots: the stability chart is not drawn: its {len(CHART_LAMBDAS)} exact margins of"
                        f" the '{model}' loop would take about {expected:.0f} s (limit {CHART_BUDGET_S:g} s)")
            return None
    return np.array(margins)


def _hatch_every_delay(ax, stable_all: np.ndarray, *, color, hatch: str, label: str) -> None:
    """Hatches the Λ cells (half a grid step each side) stable for every delay."""
    half = 0.5 * (CHART_LAMBDAS[1] - CHART_LAMBDAS[0])
    for k in np.flatnonzero(stable_all):
        ax.axvspan(CHART_LAMBDAS[k] - half, CHART_LAMBDAS[k] + half, facecolor="none",
                   edgecolor=color, hatch=hatch, lw=0, alpha=0.6, label=label)
        label = None


def stability_chart(scenario: Scenario, report: dict, path: Path) -> bool:
    """Draws the chart; False (nothing written) where a curve is over its
    time budget (`_chart_margins`)."""
    curves = {}
    for model in report["models"]:
        curves[model] = _chart_margins(scenario, model)
        if curves[model] is None:
            return False
    fig, ax = plt.subplots(figsize=(7, 4.5))
    top = max((np.nanmax(c) for c in curves.values() if np.isfinite(c).any()), default=0.0)
    top = 1.3 * top if top > 0 else 5.0
    for (model, margins), hatch in zip(curves.items(), ("//", "\\\\")):
        finite = np.isfinite(margins)
        line, = ax.plot(CHART_LAMBDAS, margins, marker="o", ms=3,
                        label=f"exact margin τ* (continuous delays), '{model}'")
        ax.fill_between(CHART_LAMBDAS, 0, np.where(finite, margins, 0.0), where=finite,
                        color=line.get_color(), alpha=0.12,
                        label=f"stable (τ < τ*, continuous delays), '{model}'")
        _hatch_every_delay(ax, ~finite, color=line.get_color(), hatch=hatch,
                           label=f"stable for every delay, '{model}'")
    net = Network.from_scenario(scenario)
    kappas = [k for k in np.linalg.eigvalsh(net.Kc) if k > 1e-12]
    tau_c = [min((np.arccos(-lam / k) / np.sqrt(k * k - lam * lam) for k in kappas if k > lam),
                 default=np.nan) for lam in CHART_LAMBDAS]
    ax.plot(CHART_LAMBDAS, tau_c, "k--", label="eq. (45) bound")
    ax.set_ylim(0, top)
    ax.set_xlabel("Λ [1/s]")
    ax.set_ylabel("delay τ [s]")
    ax.set_title(f"{report['scenario']}: stability in the (Λ, τ) plane")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
    return True


def write_plots(scenario: Scenario, report: dict, out_dir: Path) -> list[str]:
    """Writes both pictures into out_dir (the chart not where it is over
    its time budget); returns the names of those written."""
    out_dir = Path(out_dir)
    rightmost_plot(scenario, report, out_dir / "rightmost.png")
    chart = stability_chart(scenario, report, out_dir / "stability_chart.png")
    return ["rightmost.png", *(["stability_chart.png"] if chart else [])]
