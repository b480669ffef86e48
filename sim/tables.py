"""Experiment statistics as tables and plots: per-group summaries and paired comparisons by seed.

Groups are (setting, method). Summaries give mean, sample std (ddof = 1), n and the 95 % t interval.
Paired rows compare, within one setting and on the seeds both have, the reference method (the
paper's: ``mc40``, else ``mc``, else the first ``mcN``) with every other method (``reference -
method``: positive = the reference is better), and every ``NAME-vis`` method with ``NAME``
(``NAME-vis - NAME``: positive = the visibility-aware frontier is better), with the Wilcoxon
signed-rank p-value.

The shape endpoints (``SHAPE_METRICS``: F-score at 2 cm, final and its area under the curve over
iterations 1..K divided by K, in the true, estimated and aligned frames) join every summary and
comparison when all records carry them (results.json schema >= ``SHAPE_SCHEMA_VERSION``); older
records have only the completeness metrics, and the tables say so (``missing_shape_note``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sim.frame_stats import MIN_FRAME_POINTS
from sim.settings import SHAPE_SCHEMA_VERSION
from sim.stats import Paired, Summary, format_paired, format_summary, paired, summarize

METRICS = {
    "final": "final_completeness",
    "mean": "mean_completeness",
    "final_est": "final_completeness_estimated",
    "mean_est": "mean_completeness_estimated",
}
#: F-score at 2 cm (%): final, and the area under its curve over iterations 1..K divided by K.
SHAPE_METRICS = {
    "final_f": "final_fscore",
    "mean_f": "mean_fscore",
    "final_f_est": "final_fscore_estimated",
    "mean_f_est": "mean_fscore_estimated",
    "final_f_ali": "final_fscore_aligned",
    "mean_f_ali": "mean_fscore_aligned",
}
VIS = "-vis"


def has_shape(records: Sequence[Mapping[str, Any]]) -> bool:
    """Whether every record carries the shape metrics (results.json schema >= SHAPE_SCHEMA_VERSION)."""
    return bool(records) and all(all(f in r for f in SHAPE_METRICS.values()) for r in records)


def metrics_of(records: Sequence[Mapping[str, Any]]) -> dict[str, str]:
    """The metrics every record carries: completeness, and the shape metrics when all have them."""
    return {**METRICS, **(SHAPE_METRICS if has_shape(records) else {})}


def missing_shape_note(records: Sequence[Mapping[str, Any]]) -> str:
    """One line saying what records without the shape metrics lack (empty when none lack them)."""
    if not records or has_shape(records):
        return ""
    n = sum(not all(f in r for f in SHAPE_METRICS.values()) for r in records)
    return (
        f"{n} of {len(records)} runs predate the shape metrics (results.json schema"
        f" < {SHAPE_SCHEMA_VERSION}): no F-score, precision / recall or Chamfer is reported for this"
        " report; rerun it for them.\n"
    )


def _value(r: Mapping[str, Any], field: str) -> float:
    v = r[field]
    return math.nan if v is None else float(v)


def groups(records: Sequence[Mapping[str, Any]]) -> dict[tuple[str, str], list[Mapping[str, Any]]]:
    out: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in records:
        out.setdefault((str(r.get("setting", "default")), str(r.get("method", "run"))), []).append(r)
    return out


def reference_method(methods: Sequence[str]) -> str | None:
    """The paper's method among ``methods``: mc40, else mc, else the first mcN; None without one."""
    for name in ("mc40", "mc"):
        if name in methods:
            return name
    return next((m for m in methods if re.fullmatch(r"mc\d+", m)), None)


def summary_rows(records: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per (setting, method): a ``Summary`` per metric and the plan time p50."""
    rows = []
    for (setting, method), rs in groups(records).items():
        plan = [v for r in rs for v in r.get("plan_ms", []) if v is not None]
        row: dict[str, Any] = {"setting": setting, "method": method, "n": len(rs)}
        for key, field in metrics_of(records).items():
            row[key] = summarize([_value(r, field) for r in rs])
        row["plan_p50_ms"] = float(np.median(plan)) if plan else math.nan
        rows.append(row)
    return rows


def comparisons(methods: Sequence[str]) -> list[tuple[str, str]]:
    """``(a, b)`` pairs to compare as ``a - b``: reference - other, and NAME-vis - NAME."""
    ref = reference_method(methods)
    pairs = [(ref, m) for m in methods if ref is not None and m not in (ref, ref + VIS)]
    for m in methods:
        base = m[: -len(VIS)] if m.endswith(VIS) else ""
        if base in methods:
            pairs.append((m, base))
    return pairs


def paired_rows(records: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per (setting, a, b): a ``Paired`` per metric (``a - b`` by seed)."""
    by = groups(records)
    settings = list(dict.fromkeys(s for s, _ in by))
    methods = list(dict.fromkeys(m for _, m in by))
    rows = []
    metrics = metrics_of(records)
    for setting in settings:
        for a, b in comparisons(methods):
            ra, rb = by.get((setting, a)), by.get((setting, b))
            if not ra or not rb:
                continue
            row: dict[str, Any] = {"setting": setting, "a": a, "b": b}
            for key, field in metrics.items():
                row[key] = paired(
                    {int(r["seed"]): _value(r, field) for r in ra},
                    {int(r["seed"]): _value(r, field) for r in rb},
                )
            rows.append(row)
    return rows


def to_records(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """JSON-ready rows (``Summary``/``Paired`` as dicts, NaN as null)."""
    out = []
    for row in rows:
        rec: dict[str, Any] = {}
        for k, v in row.items():
            if isinstance(v, Summary | Paired):
                rec[k] = v.to_record()
            elif isinstance(v, float) and not math.isfinite(v):
                rec[k] = None
            else:
                rec[k] = v
        out.append(rec)
    return out


def markdown_summary(
    records: Sequence[Mapping[str, Any]], paper: Mapping[str, Mapping[str, Any]] | None = None
) -> str:
    """Completeness (%) per group: mean ± sample std [95 % CI], n; true and estimated object frame."""
    lines = [
        "| setting | method | n | final Comp (%) | mean Comp over iterations (%)"
        " | final Comp, est. frame (%) | mean Comp, est. frame (%) | plan p50 (ms) | paper final (%) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in summary_rows(records):
        ref = (paper or {}).get(row["setting"], {}).get(row["method"])
        ref_s = f"{ref[0]:.1f} ± {ref[1]:.1f}" if ref else "–"
        cells = " | ".join(format_summary(row[k]) for k in METRICS)
        plan = f"{row['plan_p50_ms']:.0f}" if math.isfinite(row["plan_p50_ms"]) else "–"
        lines.append(f"| {row['setting']} | {row['method']} | {row['n']} | {cells} | {plan} | {ref_s} |")
    return "\n".join(lines) + "\n"


def markdown_shape_summary(records: Sequence[Mapping[str, Any]]) -> str:
    """F-score at 2 cm (%) per group, mean ± sample std [95 % CI]: final and area under the curve
    (iterations 1..K, / K), true / estimated / aligned frames, and the final Chamfer (cm); or the line
    saying the records predate the shape metrics."""
    if not has_shape(records):
        return missing_shape_note(records)
    lines = [
        "Shape (precision / recall F-score at τ = 2 cm against points sampled on the mesh, %): final and"
        " area under the curve over iterations 1..K divided by K; Chamfer = (accuracy + completion) / 2"
        " at the end (cm, median over seeds).",
        "",
        "| setting | method | n | final F@2cm | AUC F@2cm | final F@2cm, est. frame | AUC F@2cm, est. frame"
        " | final F@2cm, aligned | AUC F@2cm, aligned | Chamfer true / est. / aligned (cm) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    groups_ = groups(records)
    for row in summary_rows(records):
        rs = groups_[(row["setting"], row["method"])]
        cells = " | ".join(format_summary(row[k]) for k in SHAPE_METRICS)
        chamfer = " / ".join(
            _median_cm([r.get(f"final_chamfer_m{sfx}") for r in rs]) for sfx in ("", "_estimated", "_aligned")
        )
        lines.append(f"| {row['setting']} | {row['method']} | {row['n']} | {cells} | {chamfer} |")
    return "\n".join(lines) + "\n"


def _median_cm(values: Sequence[float | None]) -> str:
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    return f"{100.0 * float(np.median(v)):.1f}" if v else "–"


def _paired_table(
    rows: Sequence[Mapping[str, Any]], keys: Sequence[str], headers: Sequence[str]
) -> list[str]:
    lines = [
        "| setting | a − b | n | " + " | ".join(headers) + " |",
        "|---|---|---|" + "---|" * len(headers),
    ]
    for row in rows:
        cells = " | ".join(format_paired(row[k]) for k in keys)
        lines.append(f"| {row['setting']} | {row['a']} − {row['b']} | {row['final'].n} | {cells} |")
    return lines


def markdown_paired(records: Sequence[Mapping[str, Any]]) -> str:
    """Paired differences by seed: mean [95 % CI], Wilcoxon p, seeds better/worse; empty if none.
    With the shape metrics, a second table compares on F at 2 cm (its area under the curve first:
    the primary endpoint beside the area under the completeness curve)."""
    rows = paired_rows(records)
    if not rows:
        return ""
    lines = [
        "Paired by seed, a − b in points: mean [95 % t CI], Wilcoxon signed-rank p (two-sided), "
        "seeds where a is better / worse.",
        "",
        *_paired_table(
            rows,
            list(METRICS),
            ["final Comp", "mean Comp over iterations", "final Comp, est. frame", "mean Comp, est. frame"],
        ),
    ]
    if has_shape(records):
        lines += [
            "",
            "Paired on F@2cm (points); AUC = area under the F curve over iterations 1..K divided by K:",
            "",
            *_paired_table(
                rows,
                ["mean_f", "mean_f_est", "mean_f_ali", "final_f", "final_f_est", "final_f_ali"],
                [
                    "AUC F@2cm",
                    "AUC F@2cm, est. frame",
                    "AUC F@2cm, aligned",
                    "final F@2cm",
                    "final F@2cm, est. frame",
                    "final F@2cm, aligned",
                ],
            ),
        ]
    return "\n".join(lines) + "\n"


def plot_advantage(records: Sequence[Mapping[str, Any]], path: Path) -> list[Path]:
    """The reference method's paired advantage over each other method per setting (final and mean
    completeness, and the area under the F@2cm curve when recorded; mean with its 95 % CI), as
    ``path`` (PNG) and the same name in SVG. Nothing is written (empty list) without a reference
    method and another method."""
    rows = paired_rows(records)
    if not rows:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    settings = list(dict.fromkeys(r["setting"] for r in rows))
    pairs = list(dict.fromkeys((r["a"], r["b"]) for r in rows))
    x = np.arange(len(settings))
    panels = [("final", "final completeness"), ("mean", "mean completeness over iterations")]
    if has_shape(records):
        panels.append(("mean_f", "AUC of F@2cm (/ K)"))
    width_in = max(6.0, 1.3 * len(settings) + 3.0) * 0.8 * len(panels)
    fig, axes = plt.subplots(1, len(panels), figsize=(width_in, 4.0), squeeze=False)
    width = 0.8 / max(len(pairs), 1)
    for col, (key, title) in enumerate(panels):
        ax = axes[0][col]
        for i, (a, b) in enumerate(pairs):
            sel = {r["setting"]: r[key] for r in rows if (r["a"], r["b"]) == (a, b)}
            mu = np.array([sel[s].mean_diff if s in sel else np.nan for s in settings])
            lo = np.array([sel[s].ci_low if s in sel else np.nan for s in settings])
            hi = np.array([sel[s].ci_high if s in sel else np.nan for s in settings])
            err = np.nan_to_num(np.vstack([mu - lo, hi - mu]))
            xs = x + (i - (len(pairs) - 1) / 2) * width
            ax.errorbar(xs, mu, yerr=err, fmt="o", capsize=3, label=f"{a} − {b}")
        ax.axhline(0.0, color="0.3", lw=0.8)
        ax.set_xticks(x, settings, rotation=20, fontsize=8)
        ax.set_ylabel("paired difference (points)")
        ax.set_title(f"{title}: mean and 95 % CI over seeds", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    svg = path.with_suffix(".svg")
    fig.savefig(path, dpi=150)
    fig.savefig(svg)
    plt.close(fig)
    return [path, svg]


def _median(values: Sequence[Any]) -> float:
    finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return float(np.median(finite)) if finite else math.nan


def markdown_frames(records: Sequence[Mapping[str, Any]]) -> str:
    """What the frames saw, per group, pooled over seeds (``sim.frame_stats``); empty for records
    without frame statistics."""
    if not all("frames_with_data" in r for r in records) or not records:
        return ""
    lines = [
        f"Frames: depth points per frame (median), frames with data (≥ {MIN_FRAME_POINTS} points) over all "
        "frames, "
        "the camera–object planar distance (median), robot path length (mean per run), degraded plans "
        "and their camera–object angle (median).",
        "",
        "| setting | method | points/frame | frames with data | distance (m) | path (m) | degraded"
        " | degraded angle (°) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (setting, method), rs in groups(records).items():
        with_data, frames = sum(r["frames_with_data"] for r in rs), sum(r["frames"] for r in rs)
        angles = [a for r in rs for a in r["degraded_angle_deg"]]
        dist = _median([d for r in rs for d in r["camera_object_distance_m"]])
        pts = _median([p for r in rs for p in r["depth_points"]])
        path = float(np.mean([r["path_length_m"] for r in rs]))
        ang = f"{_median(angles):.0f}" if angles else "–"
        lines.append(
            f"| {setting} | {method} | {pts:.0f} | {with_data}/{frames} ({100.0 * with_data / frames:.0f} %)"
            f" | {dist:.2f} | {path:.2f} | {len(angles)} | {ang} |"
        )
    return "\n".join(lines) + "\n"
