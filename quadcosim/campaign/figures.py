"""A campaign's figures (matplotlib, Agg), in ``figures/`` of its folder; done runs only.

* ``distribution_<metric>.png``: the histogram of each metric, one colour per pairing value;
* ``<metric>_vs_parameters.png``: each metric against each varied parameter (a random
  direction against its magnitude; a parameter of names, e.g. the disturbed vehicle, as
  categories), one colour per pairing value, with the mean per value of a grid parameter;
* ``paired_differences.png`` (paired campaigns): per metric, the paired differences A − B,
  their mean and its confidence interval, and zero.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from quadcosim.campaign.schema import Campaign
from quadcosim.campaign.stats import PairedTest, paired_frame

if TYPE_CHECKING:
    import pandas as pd

FIGURES_DIR = "figures"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _label(m) -> str:
    return f"{m.name.replace('_', ' ')} [{m.unit}]" if m.unit else m.name.replace("_", " ")


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_")


def plotted_parameters(campaign: Campaign, frame: pd.DataFrame) -> list[str]:
    """The parameter columns drawn against the metrics: a direction's magnitude, a vector's
    components, every other parameter and the pairing key."""
    out = []
    for p in campaign.parameters:
        for k in p.targets:
            if p.kind == "direction":
                out.append(f"{k}.magnitude")
            else:
                out.extend(c for c in frame.columns if c == k or c.startswith(k + "["))
    return [c for c in out if c in frame.columns]


def _groups(campaign: Campaign, done: pd.DataFrame) -> list[tuple[str, pd.DataFrame]]:
    if campaign.pairing is None:
        return [("", done)]
    key = campaign.pairing.key
    return [(str(v), done[done[key].astype(str) == str(v)]) for v in campaign.pairing.values]


def draw_figures(folder: Path, campaign: Campaign, frame: pd.DataFrame, tests: list[PairedTest]) -> list[Path]:
    """Draw every figure of the campaign; return their paths (none without done runs)."""
    done = frame[frame["status"] == "done"]
    if done.empty:
        return []
    out_dir = folder / FIGURES_DIR
    out_dir.mkdir(exist_ok=True)
    plt = _pyplot()
    paths = []
    groups = _groups(campaign, done)
    params = plotted_parameters(campaign, frame)
    for m in campaign.metrics:
        fig, ax = plt.subplots(figsize=(6, 4))
        finite = done[m.name].to_numpy(dtype=float)
        finite = finite[np.isfinite(finite)]
        bins = np.histogram_bin_edges(finite, bins=min(30, max(5, int(np.sqrt(finite.size)) + 1))) if finite.size else 10
        for label, part in groups:
            v = part[m.name].to_numpy(dtype=float)
            v = v[np.isfinite(v)]
            if v.size:
                ax.hist(v, bins=bins, alpha=0.55 if label else 0.9, label=f"{label} (n = {v.size})" if label else None)
        ax.set_xlabel(_label(m))
        ax.set_ylabel("runs")
        ax.set_title(f"{campaign.name}: {m.name.replace('_', ' ')}")
        if campaign.pairing is not None:
            ax.legend()
        paths.append(_save(fig, out_dir / f"distribution_{_safe(m.name)}.png", plt))
        if params:
            paths.append(_against(plt, out_dir, campaign, m, groups, params))
    if tests:
        paths.append(_paired(plt, out_dir, campaign, frame, tests))
    return paths


def _save(fig, path: Path, plt) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _against(plt, out_dir: Path, campaign: Campaign, m, groups, params: list[str]) -> Path:
    cols = min(3, len(params))
    rows = -(-len(params) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    grid_keys = {k for p in campaign.parameters if p.kind == "values" for k in p.targets}
    for ax, col in zip(axes.flat, params):
        numeric = all(isinstance(x, (int, float, np.number)) and not isinstance(x, bool)
                      for _, g in groups for x in g[col].dropna())  # fmt: skip
        categories = sorted({str(x) for _, g in groups for x in g[col].dropna()})
        for k, (label, part) in enumerate(groups):
            y = part[m.name].to_numpy(dtype=float)
            if numeric:
                x = part[col].to_numpy(dtype=float)
            else:
                x = np.array([categories.index(str(v)) for v in part[col]], dtype=float)
                x = x + (k - (len(groups) - 1) / 2) * 0.12
            ok = np.isfinite(x) & np.isfinite(y)
            ax.scatter(x[ok], y[ok], s=14, alpha=0.7, label=label or None)
            if numeric and col in grid_keys and ok.any():
                xs = np.unique(x[ok])
                ax.plot(xs, [np.mean(y[ok][x[ok] == v]) for v in xs], "-", alpha=0.8)
        if not numeric:
            ax.set_xticks(range(len(categories)), categories, rotation=20)
        ax.set_xlabel(col)
        ax.set_ylabel(_label(m))
    for ax in list(axes.flat)[len(params):]:
        ax.axis("off")
    if campaign.pairing is not None:
        axes.flat[0].legend(fontsize=8)
    fig.suptitle(f"{campaign.name}: {m.name.replace('_', ' ')} against the varied parameters")
    return _save(fig, out_dir / f"{_safe(m.name)}_vs_parameters.png", plt)


def _paired(plt, out_dir: Path, campaign: Campaign, frame: pd.DataFrame, tests: list[PairedTest]) -> Path:
    a, b = (str(v) for v in campaign.pairing.values[:2])  # type: ignore[union-attr]
    pairs = paired_frame(campaign, frame)
    n = len(campaign.metrics)
    cols = min(2, n)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.6 * rows), squeeze=False)
    for ax, m, t in zip(axes.flat, campaign.metrics, tests):
        d = pairs[f"{m.name}|diff"].to_numpy(dtype=float) if len(pairs) else np.empty(0)
        d = d[np.isfinite(d)]
        if d.size:
            ax.hist(d, bins=min(30, max(5, int(np.sqrt(d.size)) + 1)), alpha=0.8, color="tab:gray")
        ax.axvline(0.0, color="black", lw=1)
        if t.n:
            ax.axvline(t.mean_diff, color="tab:red", lw=1.5, label=f"mean {t.mean_diff:.3g}")
            if np.isfinite(t.ci_low):
                ax.axvspan(t.ci_low, t.ci_high, color="tab:red", alpha=0.15, label="CI of the mean")
            ax.legend(fontsize=8)
        unit = f" [{m.unit}]" if m.unit else ""
        ax.set_xlabel(f"{m.name.replace('_', ' ')}: {a} − {b}{unit}")
        ax.set_ylabel("pairs")
        ax.set_title(f"p = {t.p_value:.3g} ({t.result})" if t.p_value == t.p_value else t.result, fontsize=9)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.suptitle(f"{campaign.name}: paired differences ({a} − {b})")
    return _save(fig, out_dir / "paired_differences.png", plt)
