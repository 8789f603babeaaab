"""Figures of the studies: Figure 26 (top-6 coefficients), QQ plots, model-vs-recording plots."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _grid(k: int) -> tuple[int, int]:
    cols = min(3, k)
    return math.ceil(k / cols), cols


def _panels(fits: dict, responses: list[str], width: float, height: float):
    """(plt, figure, axes grid, fitted responses): one panel of width x height inches per response."""
    plt = _plt()
    resp = [r for r in responses if r in fits]
    rows, cols = _grid(len(resp))
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False)
    return plt, fig, axes, resp


def _finish(plt, fig, axes, used: int, path: Path, title: str | None = None) -> None:
    """Blank the panels past the first `used`, title, lay out and write the figure."""
    for ax in list(axes.flat)[used:]:
        ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)


def figure26(fits: dict, responses: list[str], path: Path) -> None:
    """Bar chart of the six most significant coefficients per response; '*' marks significance."""
    from anklelang.studies.labels import label

    plt, fig, axes, resp = _panels(fits, responses, 4.2, 3.2)
    for ax, r in zip(axes.flat, resp):
        top = fits[r].top(6)
        b = [c.b for c in top]
        ax.bar(range(len(top)), b, yerr=[c.delta_b / 2 for c in top], capsize=3,
               color=["tab:blue" if v >= 0 else "tab:red" for v in b])
        ax.set_xticks(range(len(top)), [label(c.variable) + ("*" if c.significant else "") for c in top],
                      rotation=45, ha="right", fontsize=8)
        ax.axhline(0, color="k", lw=0.6)
        ax.set_title(r, fontsize=9)
        ax.set_ylabel("coefficient")
    _finish(plt, fig, axes, len(resp), path,
            "Sensitivity: top-6 regression coefficients (* significant, alpha = 0.05)")


def qq_plots(fits: dict, responses: list[str], path: Path) -> None:
    """Standardised residuals against standard-normal quantiles, one panel per response."""
    from scipy import stats

    plt, fig, axes, resp = _panels(fits, responses, 3.4, 3.0)
    for ax, r in zip(axes.flat, resp):
        res = np.sort(fits[r].residuals)
        sd = res.std(ddof=1) or 1.0
        q = stats.norm.ppf((np.arange(1, len(res) + 1) - 0.5) / len(res))
        ax.plot(q, res / sd, ".", ms=3)
        lim = max(3.0, float(np.abs(res / sd).max()))
        ax.plot([-lim, lim], [-lim, lim], "k--", lw=0.7)
        ax.set_title(f"{r} (mR²={fits[r].mr2:.3f})", fontsize=9)
        ax.set_xlabel("standard normal quantile", fontsize=8)
        ax.set_ylabel("standardised residual", fontsize=8)
    _finish(plt, fig, axes, len(resp), path)


def model_vs_recording(rows: list[dict], path: Path, title: str) -> None:
    """Figures 31/34: per response, the recording with its range bar and the model value.

    rows: dicts with case, response, unit, value (recording), lower, upper, model.
    """
    plt = _plt()
    cases = sorted({r["case"] for r in rows})
    fig, axes = plt.subplots(len(cases), 2, figsize=(11, 3.0 * len(cases)), squeeze=False)
    for i, case in enumerate(cases):
        for j, unit in enumerate(("deg", "mm")):
            ax = axes[i, j]
            sel = [r for r in rows if r["case"] == case and r["unit"] == unit]
            x = np.arange(len(sel))
            if sel:
                val = np.array([r["value"] for r in sel])
                lo = np.array([r["lower"] for r in sel])
                hi = np.array([r["upper"] for r in sel])
                ax.errorbar(x - 0.1, val, yerr=[val - lo, hi - val], fmt="o", color="k", capsize=3,
                            label="recording (range)")
                ax.plot(x + 0.1, [r["model"] for r in sel], "s", color="tab:red", label="model")
                ax.set_xticks(x, [r["response"] for r in sel], rotation=45, ha="right", fontsize=7)
            ax.axhline(0, color="grey", lw=0.5)
            ax.set_title(f"{case}: {'orientation (deg)' if unit == 'deg' else 'position (mm)'}", fontsize=9)
            if i == 0 and j == 0:
                ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)
