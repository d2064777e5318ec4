"""Box plots of a campaign's metric, one box per group of runs."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def box_plot(labels: Sequence[str], values: Sequence[Sequence[float]], metric: str, path: str | Path) -> None:
    """One box per group (median, quartiles, whiskers at 1.5 IQR) and each run as a point; NaN values left out."""
    data = [np.asarray([v for v in vs if math.isfinite(v)], dtype=np.float64) for vs in values]
    width = max(4.0, 1.1 * len(labels) + 2.0)
    fig, ax = plt.subplots(figsize=(min(width, 16.0), 4.0))
    try:
        shown = [d if d.size else np.array([np.nan]) for d in data]
        ax.boxplot(shown, showfliers=False)
        ax.set_xticks(
            range(1, len(labels) + 1),
            labels,
            rotation=20 if len(labels) > 4 else 0,
            ha="right" if len(labels) > 4 else "center",
        )
        for i, d in enumerate(data):
            # Points spread evenly across the box (no random jitter: the figure is the same on every call).
            x = i + 1 + (np.linspace(-0.15, 0.15, d.size) if d.size > 1 else np.zeros(d.size))
            ax.plot(x, d, "o", ms=3, alpha=0.6, color="tab:blue")
        ax.set_ylabel(metric)
        ax.set_title(f"{metric} ({', '.join(f'n={d.size}' for d in data)})" if len(data) <= 6 else metric)
        ax.grid(axis="y", alpha=0.3)
        fig.tight_layout()
        fig.savefig(path, dpi=100)
    finally:
        plt.close(fig)
