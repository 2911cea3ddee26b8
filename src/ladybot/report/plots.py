"""Plots a person would rather look at than read: predicted vs true future positions."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ladybot.io import write_figure


def plot_predictions(samples: list[dict], path: str | Path) -> Path:
    """Predicted vs true future positions for a few test windows per class (top view).

    Each sample: ``observed (W+1, 3)`` of the named box, ``true (3,)``, ``pred (3,)``,
    ``cls``, ``lookahead_s``, ``correct`` (bool: the named box was picked).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    classes = list(dict.fromkeys(s["cls"] for s in samples))
    per = max(sum(s["cls"] == c for s in samples) for c in classes)
    fig, axes = plt.subplots(len(classes), per, figsize=(2.6 * per, 2.6 * len(classes)), squeeze=False)
    for row, c in enumerate(classes):
        mine = [s for s in samples if s["cls"] == c]
        for col in range(per):
            ax = axes[row][col]
            if col >= len(mine):
                ax.axis("off")
                continue
            s = mine[col]
            o = np.asarray(s["observed"])
            ax.plot(o[:, 0], o[:, 1], ".", color="0.6", ms=3, label="observed window")
            ax.plot(*s["true"][:2], "o", color="tab:green", label="true future")
            ax.plot(*s["pred"][:2], "x", color="tab:red" if not s["correct"] else "tab:blue", ms=9,
                    mew=2, label="predicted")
            ax.set_title(f"{c}, L = {s['lookahead_s']:.2f} s", fontsize=8)
            ax.set_aspect("equal", adjustable="datalim")
            ax.tick_params(labelsize=6)
    axes[0][0].legend(fontsize=6, loc="best")
    fig.suptitle("Predicted (x) vs true (o) future position, top view (m); red x: wrong box picked", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    write_figure(path, fig, dpi=110)
    plt.close(fig)
    return path
