"""Where is the misfit?  Normalised residuals grouped by case, bone, DOF and input window.

The share of the total squared normalised residual that falls in each group
says where the model is wrong; the sentence names the dominant channel, the
cases that carry it and the input angle after which it exceeds the recording
uncertainty.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from anklelang.diagnose.observations import Observations

WINDOW_DEG = 10.0


@dataclass
class Group:
    case: str
    bone: str
    quantity: str
    window: str  # e.g. "10-20 deg" or "end"
    n: int
    share: float  # fraction of total sum z^2
    mean_z: float  # signed mean normalised residual (simulated - recorded)
    rms_z: float


@dataclass
class Location:
    groups: list[Group]
    channel_share: dict[str, float]  # "bone quantity" -> share
    case_share: dict[str, float]
    sentence: str
    total_chi2: float

    def to_dict(self) -> dict:
        return {"sentence": self.sentence, "total_chi2": self.total_chi2,
                "channel_share": self.channel_share, "case_share": self.case_share,
                "groups": [g.__dict__ for g in self.groups]}


def window_label(x: float, width: float = WINDOW_DEG) -> str:
    if not np.isfinite(x):
        return "end"
    lo = np.floor(abs(x) / width) * width
    if abs(x) == lo and lo > 0:
        lo -= width  # a value on a boundary belongs to the window it closes
    return f"{lo:g}-{lo + width:g} deg"


def locate(obs: Observations, z: np.ndarray) -> Location:
    z = np.asarray(z, float)
    z2 = z * z
    total = float(z2.sum())
    denom = total if total > 0 else 1.0
    windows = np.array([window_label(x) for x in obs.input_deg], dtype=object)
    groups: list[Group] = []
    keys = list(dict.fromkeys(zip(obs.case, obs.bone, obs.quantity, windows)))
    for case, bone, q, w in keys:
        m = (obs.case == case) & (obs.bone == bone) & (obs.quantity == q) & (windows == w)
        groups.append(Group(case, bone, q, w, int(m.sum()), float(z2[m].sum() / denom),
                            float(z[m].mean()), float(np.sqrt(z2[m].mean()))))
    channel_share = _shares(obs.bone + " " + obs.quantity, z2, denom)
    case_share = _shares(obs.case, z2, denom)
    return Location(groups, channel_share, case_share, _sentence(obs, z, channel_share, total),
                    total)


def _shares(labels: np.ndarray, z2: np.ndarray, denom: float) -> dict[str, float]:
    out = {str(k): float(z2[labels == k].sum() / denom) for k in dict.fromkeys(labels.tolist())}
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def _sentence(obs: Observations, z: np.ndarray, channel_share: dict[str, float], total: float) -> str:
    n = len(z)
    if n == 0:
        return "There are no recorded values to compare."
    if total <= 2.0 * n:
        return (f"The model fits the recordings within their uncertainty (RMS normalised residual "
                f"{np.sqrt(total / n):.2f}); no region of misfit stands out.")
    channel, share = next(iter(channel_share.items()))
    bone, q = channel.split(" ", 1)
    m = (obs.bone == bone) & (obs.quantity == q)
    z2 = z * z
    within = z2[m].sum()
    by_case = sorted(((c, float(z2[m & (obs.case == c)].sum() / within)) for c in obs.cases()
                      if (m & (obs.case == c)).any()), key=lambda kv: -kv[1])
    carriers, acc = [], 0.0
    for c, s in by_case:
        carriers.append(c)
        acc += s
        if acc >= 0.75:
            break
    where = (f"in case {carriers[0]}" if len(carriers) == 1 else
             f"in cases {', '.join(carriers)}") if len(carriers) < len(by_case) else "in every case"
    sign = float(np.mean(z[m]))
    direction = "the model over-predicts it" if sign > 0 else "the model under-predicts it"
    text = f"{100 * share:.0f} % of the misfit is {bone} {q} {where} ({direction}"
    onset = _onset(obs, z, m & np.isin(obs.case, carriers))
    if onset is not None:
        text += f", exceeding the recording uncertainty after {onset:g}° of input rotation"
    text += ")."
    others = [f"{k} {100 * v:.0f} %" for k, v in list(channel_share.items())[1:3] if v >= 0.05]
    if others:
        text += " Next: " + ", ".join(others) + "."
    return text


def _onset(obs: Observations, z: np.ndarray, mask: np.ndarray) -> float | None:
    """Smallest input angle beyond which |z| > 1 at every recorded point of the channel."""
    x = np.abs(obs.input_deg[mask])
    a = np.abs(z[mask])
    if not np.all(np.isfinite(x)) or len(np.unique(x)) < 3:
        return None
    order = np.argsort(x)
    x, a = x[order], a[order]
    bad = a > 1.0
    if not bad[-1]:
        return None
    i = len(bad) - 1
    while i > 0 and bad[i - 1]:
        i -= 1
    return float(x[i - 1]) if i > 0 else float(x[0])


def heatmap(obs: Observations, z: np.ndarray, path, title: str = "Normalised residual") -> None:
    """Rows: bone quantity; columns: case x input window; colour: mean signed residual."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    z = np.asarray(z, float)
    windows = np.array([window_label(x) for x in obs.input_deg], dtype=object)
    rows = [f"{b} {q}" for b, q in obs.channels()]
    cols = list(dict.fromkeys(zip(obs.case.tolist(), windows.tolist())))
    grid = np.full((len(rows), len(cols)), np.nan)
    labels = obs.bone + " " + obs.quantity
    for i, r in enumerate(rows):
        for j, (c, w) in enumerate(cols):
            m = (labels == r) & (obs.case == c) & (windows == w)
            if m.any():
                grid[i, j] = z[m].mean()
    lim = max(3.0, float(np.nanmax(np.abs(grid))) if np.isfinite(grid).any() else 3.0)
    fig, ax = plt.subplots(figsize=(max(5.0, 0.55 * len(cols) + 2.5), max(2.5, 0.4 * len(rows) + 1.8)))
    im = ax.imshow(grid, cmap="RdBu_r", vmin=-lim, vmax=lim, aspect="auto")
    ax.set_yticks(range(len(rows)), rows)
    ax.set_xticks(range(len(cols)), [f"{c}\n{w}" for c, w in cols], rotation=60, ha="right", fontsize=7)
    for i in range(len(rows)):
        for j in range(len(cols)):
            if np.isfinite(grid[i, j]):
                ax.text(j, i, f"{grid[i, j]:.1f}", ha="center", va="center", fontsize=6)
    fig.colorbar(im, ax=ax, label="(simulated - recorded) / uncertainty")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
