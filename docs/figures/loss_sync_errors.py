"""The README's Monte Carlo figure of single runs: the synchronisation error
of the paper scenario (delay 0.5 s, exact engine, seed 1) with losses 0,
0.2 and 0.5.  Run from the repository root:

    .venv/bin/python docs/figures/loss_sync_errors.py   # -> docs/figures/loss_sync_errors.png
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drakesync.plots import save_figure  # noqa: E402
from drakesync.results import sync_error  # noqa: E402
from drakesync.scenario import load_scenario, with_overrides  # noqa: E402
from drakesync.simulate import simulate  # noqa: E402
from drakesync.style import DELAY_COLORS  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
LOSSES = (0.0, 0.2, 0.5)


def main() -> None:
    base = load_scenario(ROOT / "diagrams" / "paper.yaml")
    fig, ax = plt.subplots(figsize=(8.0, 4.5), layout="constrained")
    for color, loss in zip(DELAY_COLORS, LOSSES):
        result = simulate(with_overrides(base, {"communication.loss": loss, "communication.seed": 1,
                                                "simulation.engine": "exact"}))
        ax.semilogy(result.t, np.maximum(sync_error(result.q), 1e-16), color=color,
                    label=f"loss {loss:g}: {result.status},"
                    f" settled at {result.metrics.settling_time_s:.1f} s")
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("max_ij |q_i − q_j| (rad)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    ax.set_title("paper scenario, delay 0.5 s: synchronisation error with lost messages (seed 1)")
    save_figure(fig, ROOT / "docs" / "figures" / "loss_sync_errors.png")


if __name__ == "__main__":
    main()
