"""A campaign's ``report.md``: what was run, the summary statistics, the paired test and its
verdict, the figures, and the runs that failed. Also ``statistics.json`` (the same numbers)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from quadcosim.campaign import records as rec_io
from quadcosim.campaign.figures import draw_figures
from quadcosim.campaign.progress import duration_text
from quadcosim.campaign.schema import Campaign
from quadcosim.campaign.stats import as_rows, paired_tests, summary, verdict

REPORT_FILE = "report.md"
STATISTICS_FILE = "statistics.json"


def _num(x: Any) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def _cell(x: Any) -> str:
    return str(x).replace("|", "\\|").replace("\n", " ")


def write_report(folder: Path, campaign: Campaign, records: dict[int, dict[str, Any]], info: dict[str, Any]) -> Path:
    """Write ``report.md``, ``statistics.json`` and the figures of ``records``; return the report's path."""
    frame = rec_io.table(campaign, records)
    tests = paired_tests(campaign, frame) if campaign.test_enabled() else []
    figures = draw_figures(folder, campaign, frame, tests)
    table = summary(campaign, frame)
    sentence = verdict(campaign, tests)
    s = campaign.campaign
    counts = info.get("counts", {})
    lines = [f"# Campaign `{campaign.name}`", ""]
    if s.description:
        lines += [s.description, ""]
    lines += [
        f"- status: **{info.get('status', 'done')}**: {len(records)} of {info.get('total', len(records))} runs finished "
        f"({counts.get('done', 0)} done, {counts.get('failed', 0)} failed, {counts.get('timeout', 0)} timed out)",
        f"- base scenario: `{s.scenario}` (as flown: `{rec_io.BASE_SCENARIO_FILE}`); campaign as run: "
        f"`{rec_io.CAMPAIGN_FILE}`",
        f"- {s.runs} draw(s), seed {s.seed}, scenario seed: {s.scenario_seed}; time limit {s.time_limit:g} s per run, "
        f"{s.retries} retr{'y' if s.retries == 1 else 'ies'}; run folders kept: {s.keep}",
    ]
    for k, ses in enumerate(rec_io.read_sessions(folder)):
        if ses.get("status") == "running":  # it never wrote its end: the campaign process was killed
            lines.append(f"- session {k + 1}, {ses.get('started', '?')}: killed before its end ({ses.get('to_fly', 0)} "
                         f"run(s) to fly on the {ses.get('cluster', '?')})")
            continue
        lines.append(f"- session {k + 1}, {ses.get('started', '?')}: {ses.get('finished', 0)} of {ses.get('to_fly', 0)} "
                     f"run(s) finished ({ses.get('status', '?')}) in {duration_text(float(ses.get('wall_s', 0.0)))} on the "
                     f"{ses.get('cluster', '?')}")
    walls = [r["wall_time_s"] for r in records.values() if isinstance(r.get("wall_time_s"), (int, float))]
    if walls:
        lines.append(f"- wall time per run: median {sorted(walls)[len(walls) // 2]:.1f} s, max {max(walls):.1f} s")
    lines += ["", "## Varied", "", "| key | how |", "|---|---|"]
    for p in campaign.parameters:
        lines.append(f"| `{', '.join(p.targets)}` | {_cell(p.describe())} |")
    if campaign.pairing is not None:
        lines.append(f"| `{campaign.pairing.key}` | paired: every draw flown with each of "
                     f"{', '.join(_cell(v) for v in campaign.pairing.values)} |")
    if campaign.overrides:
        lines += ["", "Set in every run: " + ", ".join(f"`{k}` = `{_cell(json.dumps(v))}`" for k, v in campaign.overrides.items())]
    lines += ["", "## Metrics", "", "| metric | from | unit | better |", "|---|---|---|---|"]
    for m in campaign.metrics:
        how = f"{m.reduce} of " if m.reduce else ""
        lines.append(f"| `{m.name}` | {how}`{m.source}.json: {m.path}` | {m.unit or '—'} | {m.better} |")
    lines += ["", "## Summary statistics (done runs)", ""]
    groups = [c for c in table.columns if c not in ("metric", "unit", "n", "mean", "std", "min", "median", "max")]
    head = [*groups, "metric", "n", "mean", "std", "min", "median", "max"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for _, row in table.iterrows():
        lines.append("| " + " | ".join([*(_cell(row[g]) for g in groups), f"{row['metric']}" + (f" [{row['unit']}]" if row['unit'] else ""),
                                        str(row["n"]), *(_num(row[k]) for k in ("mean", "std", "min", "median", "max"))]) + " |")
    if tests:
        a, b = (str(v) for v in campaign.pairing.values[:2])  # type: ignore[union-attr]
        st = campaign.statistics
        conf = st.confidence if st is not None else 0.95
        lines += ["", f"## Paired comparison: {a} − {b}", "",
                  f"Per draw, the difference d = metric({a}) − metric({b}) of the two runs of the same draw. "
                  f"CI: {conf:.0%} confidence interval of the mean of d, Student t (mean ± t·s/√n). Test: Wilcoxon "
                  "signed-rank of d (scipy.stats.wilcoxon, two-sided, zero differences dropped).", "",
                  f"| metric | pairs (d ≠ 0) | mean {a} | mean {b} | mean d | mean d / mean {b} | {conf:.0%} CI of mean d | "
                  "median d | W | p | result |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for t in tests:
            unit = f" [{t.unit}]" if t.unit else ""
            rel = f"{t.relative:+.3g} %" if t.relative == t.relative else "—"
            lines.append(f"| {t.metric}{unit} ({t.better} is better) | {t.n} ({t.n_nonzero}) | {_num(t.mean_a)} | {_num(t.mean_b)} | "
                         f"{_num(t.mean_diff)} | {rel} | [{_num(t.ci_low)}, {_num(t.ci_high)}] | {_num(t.median_diff)} | "
                         f"{_num(t.statistic)} | {_num(t.p_value)} | {t.result} |")
        lines += ["", f"**Verdict.** {sentence}"]
    if figures:
        lines += ["", "## Figures", ""]
        lines += [f"![{p.stem}]({p.relative_to(folder).as_posix()})" for p in figures]
    bad = [records[k] for k in sorted(records) if records[k].get("status") != "done"]
    if bad:
        lines += ["", "## Failed and timed-out runs (`failed.json`)", "", "| run | status | attempts | error | folder |",
                  "|---|---|---|---|---|"]
        for r in bad:
            first = (r.get("error") or "").strip().splitlines()
            lines.append(f"| {r['run_id']} | {r['status']} | {r.get('attempts', 1)} | {_cell(first[0] if first else '')} | "
                         f"{_cell(r.get('folder') or '—')} |")
    path = folder / REPORT_FILE
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    stats = {"summary": json.loads(table.to_json(orient="records")), "paired": as_rows(tests), "verdict": sentence,
             "counts": counts, "status": info.get("status", "done")}
    (folder / STATISTICS_FILE).write_text(json.dumps(_clean(stats), indent=2, default=str) + "\n", encoding="utf-8")
    return path


def _clean(x: Any) -> Any:
    """``x`` with NaN and infinities as None (JSON has neither)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x
