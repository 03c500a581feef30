"""The statistics of a campaign's runs: summaries per group, and the paired test.

Only runs that are ``done`` count; a metric a run did not give (NaN: e.g. a disturbance never
rejected) leaves that run out of that metric's figures, and the tables say how many counted.

Summary (:func:`summary`): per group of the grid and pairing values (e.g. per team size, per
inner loop) and metric: n, mean, standard deviation (n − 1), min, median, max.

Paired comparison (:func:`paired_tests`), for a campaign paired over two values A and B (e.g.
``anfis`` and ``backstepping``): for every draw and grid point flown by both, the difference
d = metric(A) − metric(B). Per metric: the mean of d with its confidence interval from Student's
t distribution (mean ± t₍₁₊c₎/₂,ₙ₋₁ · s/√n, the ``[statistics] confidence``, 95 % by default),
the median of d, and the Wilcoxon signed-rank test of d (``scipy.stats.wilcoxon``, two-sided,
zero differences dropped) with its p-value. A metric's result is ``A better``, ``B better``
(p < ``alpha`` and the median difference on that metric's ``better`` side) or ``no significant
difference``.

Verdict (:func:`verdict`), on the metrics the claim rests on (``[statistics] metrics``, default
all): *supported* when A is significantly better on at least one and worse on none;
*contradicted* when B is significantly better on at least one and A on none; *mixed* when each
is better on some; *not supported* when no difference is significant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from quadcosim.campaign.schema import Campaign

if TYPE_CHECKING:
    import pandas as pd


def group_columns(campaign: Campaign, frame: pd.DataFrame) -> list[str]:
    """The columns that tell the groups of the summary apart: the grid parameters' and the pairing key's."""
    keys = [k for p in campaign.parameters if p.kind == "values" for k in p.targets]
    if campaign.pairing is not None:
        keys.append(campaign.pairing.key)
    return [c for k in keys for c in frame.columns if c == k or c.startswith(k + "[")]


def summary(campaign: Campaign, frame: pd.DataFrame) -> pd.DataFrame:
    """One row per group and metric: ``n``, ``mean``, ``std``, ``min``, ``median``, ``max`` of the done runs."""
    import pandas as pd

    done = frame[frame["status"] == "done"]
    groups = group_columns(campaign, frame)
    rows = []
    grouped = done.groupby(groups, sort=True, dropna=False) if groups else [((), done)]
    for key, part in grouped:
        key = key if isinstance(key, tuple) else (key,)
        for m in campaign.metrics:
            v = part[m.name].to_numpy(dtype=float)
            v = v[np.isfinite(v)]
            rows.append({**dict(zip(groups, key)), "metric": m.name, "unit": m.unit, "n": int(v.size),
                         "mean": float(v.mean()) if v.size else math.nan,
                         "std": float(v.std(ddof=1)) if v.size > 1 else math.nan,
                         "min": float(v.min()) if v.size else math.nan,
                         "median": float(np.median(v)) if v.size else math.nan,
                         "max": float(v.max()) if v.size else math.nan})
    return pd.DataFrame(rows, columns=[*groups, "metric", "unit", "n", "mean", "std", "min", "median", "max"])


def paired_frame(campaign: Campaign, frame: pd.DataFrame) -> pd.DataFrame:
    """One row per (draw, grid point) flown and done by both pairing values: ``draw``, the grid
    columns, and per metric ``<metric>|A``, ``<metric>|B`` and ``<metric>|diff`` (A − B)."""
    import pandas as pd

    assert campaign.pairing is not None
    a, b = campaign.pairing.values[:2]
    key = campaign.pairing.key
    done = frame[frame["status"] == "done"]
    grid = [c for c in group_columns(campaign, frame) if c != key]
    index = ["draw", *grid]
    sides = {}
    for label, value in (("A", a), ("B", b)):
        part = done[done[key].astype(str) == str(value)]
        sides[label] = part.set_index(index)[[m.name for m in campaign.metrics]]
    joined = sides["A"].join(sides["B"], how="inner", lsuffix="|A", rsuffix="|B")
    for m in campaign.metrics:
        joined[f"{m.name}|diff"] = joined[f"{m.name}|A"] - joined[f"{m.name}|B"]
    return joined.reset_index() if len(joined) else pd.DataFrame(columns=[*index, *joined.columns])


@dataclass(frozen=True)
class PairedTest:
    """The paired comparison of one metric (A − B); see the module docstring."""

    metric: str
    unit: str
    better: str
    n: int
    n_nonzero: int
    mean_a: float
    mean_b: float
    mean_diff: float
    ci_low: float
    ci_high: float
    median_diff: float
    statistic: float
    p_value: float
    result: str

    @property
    def relative(self) -> float:
        """The mean difference as a share of B's mean [%] (nan when B's mean is 0)."""
        return 100.0 * self.mean_diff / abs(self.mean_b) if self.mean_b else math.nan


def _t_interval(d: np.ndarray, confidence: float) -> tuple[float, float]:
    from scipy import stats

    if d.size < 2:
        return math.nan, math.nan
    half = float(stats.t.ppf(0.5 + confidence / 2.0, d.size - 1) * d.std(ddof=1) / math.sqrt(d.size))
    return float(d.mean()) - half, float(d.mean()) + half


def _wilcoxon(d: np.ndarray) -> tuple[float, float]:
    from scipy import stats

    if d.size == 0 or not np.any(d != 0):
        return math.nan, 1.0 if d.size else math.nan
    try:
        res = stats.wilcoxon(d, alternative="two-sided", zero_method="wilcox")
    except ValueError:
        return math.nan, math.nan
    return float(res.statistic), float(res.pvalue)


def paired_tests(campaign: Campaign, frame: pd.DataFrame) -> list[PairedTest]:
    """The paired comparison of every metric (empty for an unpaired campaign)."""
    if campaign.pairing is None or len(campaign.pairing.values) < 2:
        return []
    st = campaign.statistics
    alpha = st.alpha if st is not None else 0.05
    confidence = st.confidence if st is not None else 0.95
    a, b = (str(v) for v in campaign.pairing.values[:2])
    pairs = paired_frame(campaign, frame)
    out = []
    for m in campaign.metrics:
        cols = pairs[[f"{m.name}|A", f"{m.name}|B"]].to_numpy(dtype=float) if len(pairs) else np.empty((0, 2))
        ok = np.all(np.isfinite(cols), axis=1)
        va, vb = cols[ok, 0], cols[ok, 1]
        d = va - vb
        lo, hi = _t_interval(d, confidence)
        w, p = _wilcoxon(d)
        med = float(np.median(d)) if d.size else math.nan
        result = "no significant difference"
        if p == p and p < alpha and med != 0:
            a_better = med < 0 if m.better == "lower" else med > 0
            result = f"{a} better" if a_better else f"{b} better"
        out.append(PairedTest(m.name, m.unit, m.better, int(d.size), int(np.count_nonzero(d)),
                              float(va.mean()) if d.size else math.nan,
                              float(vb.mean()) if d.size else math.nan, float(d.mean()) if d.size else math.nan,
                              lo, hi, med, w, p, result))  # fmt: skip
    return out


def verdict(campaign: Campaign, tests: list[PairedTest]) -> str:
    """One sentence: what the paired comparison found, and whether the claim holds (module docstring)."""
    if not tests or campaign.pairing is None:
        return ""
    st = campaign.statistics
    a, b = (str(v) for v in campaign.pairing.values[:2])
    alpha = st.alpha if st is not None else 0.05
    n = max(t.n for t in tests)
    a_wins = [_sized(t) for t in tests if t.result == f"{a} better"]
    b_wins = [_sized(t) for t in tests if t.result == f"{b} better"]
    ties = [t.metric for t in tests if t.result == "no significant difference"]
    parts = []
    if a_wins:
        parts.append(f"{a} did better than {b} on {_names(a_wins)}")
    if b_wins:
        parts.append(f"{b} did better than {a} on {_names(b_wins)}" if not a_wins else f"worse on {_names(b_wins)}")
    if ties:
        parts.append(("neither significantly on " if parts else f"{a} and {b} did not differ significantly on ")
                     + _names(ties))
    found = ", ".join(parts[:-1]) + (", and " if len(parts) > 1 else "") + parts[-1]
    rest = claim_tests(campaign, tests)
    label = _claim_label([t.metric for t in rest if t.result == f"{a} better"],
                         [t.metric for t in rest if t.result == f"{b} better"])
    claim = (st.claim if st is not None else "") or f"{a} is better than {b}"
    on = "" if len(rest) == len(tests) else f"judged on {_names([t.metric for t in rest])}, "
    return (f"Over {n} paired draw(s), {found} (Wilcoxon signed-rank, α = {alpha:g}; in brackets the mean "
            f"difference {a} − {b} as a share of {b}'s mean): {on}the claim that {claim} is {label} by this campaign.")


def _sized(t: PairedTest) -> str:
    """``peak_deviation (+0.16 %)``."""
    return f"{t.metric} ({t.relative:+.2g} %)" if t.relative == t.relative else t.metric


def _claim_label(a_wins: list[str], b_wins: list[str]) -> str:
    if a_wins and not b_wins:
        return "supported"
    if b_wins and not a_wins:
        return "contradicted"
    if a_wins and b_wins:
        return "only partly supported (mixed)"
    return "not supported (no significant difference)"


def _names(items: list[str]) -> str:
    items = [i.replace("_", " ") for i in items]  # metric names as words
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def claim_tests(campaign: Campaign, tests: list[PairedTest]) -> list[PairedTest]:
    """The tests of the metrics the verdict rests on."""
    wanted = campaign.statistics.metrics if campaign.statistics is not None and campaign.statistics.metrics else None
    return [t for t in tests if wanted is None or t.metric in wanted]


def as_rows(tests: list[PairedTest]) -> list[dict[str, Any]]:
    """The tests as plain dicts (for JSON)."""
    from dataclasses import asdict

    return [{**asdict(t), "relative_percent": t.relative} for t in tests]
