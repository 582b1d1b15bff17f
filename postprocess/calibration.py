"""The calibration's tables and figures (``./run.sh calibrate``, docs/calibration.md):
``compute_*`` take and return DataFrames, ``plot_*`` draw results/calibration/*.png."""
from __future__ import annotations

import numpy as np
import pandas as pd

RESIDUAL_COLUMNS = ["target", "x", "y", "low", "high", "held_out", "model", "residual", "z", "data", "within"]


def compute_residuals(points: pd.DataFrame) -> pd.DataFrame:
    """The measured points (target, x, y or low/high, held_out, model, residual, z) with
    ``data`` (y, or the band's middle) and ``within`` (the model inside the band, or within
    one sigma of y: |z| <= 1; NaN when not measured)."""
    df = points.copy()
    for c in ("y", "low", "high", "model", "residual", "z"):
        df[c] = pd.to_numeric(df[c], errors="coerce")
    df["data"] = df["y"].where(df["y"].notna(), (df["low"] + df["high"]) / 2)
    z = df["z"].to_numpy(float)
    df["within"] = np.where(np.isfinite(z), np.abs(z) <= 1.0 + 1e-12, np.nan)
    band = df["y"].isna() & np.isfinite(df["residual"])
    df.loc[band, "within"] = (df.loc[band, "residual"] == 0).astype(float)
    return df[RESIDUAL_COLUMNS]


def compute_history(history: pd.DataFrame) -> pd.DataFrame:
    """The history (eval, loss) in order, with the best loss so far ``best``."""
    h = history.sort_values("eval").reset_index(drop=True)
    h["best"] = h["loss"].cummin()
    return h


def _figure(w=5.2, h=3.6):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt, *plt.subplots(figsize=(w, h))


def plot_target(residuals: pd.DataFrame, target: str, xlabel: str, ylabel: str, png: str) -> str:
    """results/calibration/<target>.png: the data (points, or bands as bars) and the fitted
    model's values against x, fitted points filled, held-out ones open."""
    plt, fig, ax = _figure()
    d = residuals[residuals["target"] == target]
    xs = list(d["x"])
    try:
        pos = [float(x) for x in xs]
    except ValueError:
        pos = list(range(len(xs)))
        ax.set_xticks(pos, xs)
    for p, r in zip(pos, d.itertuples()):
        if np.isfinite(r.y):
            ax.plot(p, r.y, "s", color="k", mfc="k" if not r.held_out else "w", ms=6)
        else:
            ax.plot([p, p], [r.low, r.high], "-", color="k", lw=4, alpha=0.35)
        if np.isfinite(r.model):
            ax.plot(p, r.model, "o", color="C3", mfc="C3" if not r.held_out else "w", ms=6)
    ax.plot([], [], "s", color="k", label="data (open: held out)")
    ax.plot([], [], "o", color="C3", label="model, fitted preset")
    ax.set(xlabel=xlabel, ylabel=ylabel, title=target)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)
    return png


def plot_history(history: pd.DataFrame, png: str) -> str:
    """results/calibration/history.png: each evaluated set's loss and the best so far."""
    plt, fig, ax = _figure(5.2, 3.2)
    ax.plot(history["eval"], history["loss"], ".", color="0.5", label="parameter set")
    ax.plot(history["eval"], history["best"], "-", color="C0", label="best so far")
    ax.set(xlabel="evaluation", ylabel="loss (mean z²)", yscale="log" if (history["loss"] > 0).all() else "linear")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)
    return png
