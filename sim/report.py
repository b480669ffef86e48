"""Experiment reports: results.json, completeness plots, a markdown table, PLY reconstructions, config.

``write_report(out_dir, results, config)`` is shared by ``mua-nbv experiment`` and the distributed demo.
``results`` are ``EpisodeResult`` objects (PLY files need their revealed voxels) or plain records
(``EpisodeResult.to_record()``; then no PLY is written).
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sim import tables
from sim.registration_truth import CORRECT_DEG, CORRECT_M
from sim.settings import SCHEMA_VERSION, SystemConfig, system_config_to_dict, to_toml
from sim.stats import format_summary, summarize

log = logging.getLogger(__name__)

TIMING_KEYS = ("timing_ms", "planner_timing_ms", "plan_ms", "plan_p50_ms", "registration_ms", "time_ms")


def strip_timing(record: Any) -> Any:
    """A record without its wall-clock fields (the only part of a run that is not reproducible)."""
    if isinstance(record, Mapping):
        return {k: strip_timing(v) for k, v in record.items() if k not in TIMING_KEYS}
    if isinstance(record, list):
        return [strip_timing(v) for v in record]
    return record


def _record(result: Any) -> dict[str, Any]:
    return dict(result) if isinstance(result, Mapping) else result.to_record()  # type: ignore[no-any-return]


def summary_rows(records: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per (setting, method) with a ``sim.stats.Summary`` per metric (see ``sim.tables``)."""
    return tables.summary_rows(records)


def _groups(records: Sequence[Mapping[str, Any]]) -> dict[tuple[str, str], list[Mapping[str, Any]]]:
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in records:
        groups.setdefault((str(r.get("setting", "default")), str(r.get("method", "run"))), []).append(r)
    return groups


def _finite(values: Sequence[float]) -> list[float]:
    return [float(v) for v in values if v is not None and math.isfinite(v)]


def _quantiles(values: Sequence[float]) -> tuple[float, float]:
    """(median, p90) or (nan, nan) of an empty list."""
    if not values:
        return math.nan, math.nan
    a = np.asarray(values, dtype=float)
    return float(np.median(a)), float(np.percentile(a, 90))


def _q(pair: tuple[float, float], digits: int) -> str:
    return "–" if math.isnan(pair[0]) else f"{pair[0]:.{digits}f} / {pair[1]:.{digits}f}"


def registration_rows(records: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per (setting, method): completeness in the three frames, pose error, registration time."""
    rows = []
    for (setting, method), rs in _groups(records).items():
        plan = [v for r in rs for v in r.get("plan_ms", []) if v is not None]
        reg = [v for r in rs for v in r.get("registration_ms", []) if v is not None]
        # Pose error over the planning iterations 1..K, and after the third (the registration target).
        pos = [v for r in rs for v in r.get("position_error_m", [])[1:]]
        head = [v for r in rs for v in r.get("heading_error_deg", [])[1:]]
        pos3 = [v for r in rs for v in r.get("position_error_m", [])[4:]]
        head3 = [v for r in rs for v in r.get("heading_error_deg", [])[4:]]
        rows.append(
            {
                "setting": setting,
                "method": method,
                "n": len(rs),
                "final": [r["final_completeness"] for r in rs],
                "mean": [r["mean_completeness"] for r in rs],
                "final_est": [r["final_completeness_estimated"] for r in rs],
                "mean_est": [r["mean_completeness_estimated"] for r in rs],
                "final_ali": [r.get("final_completeness_aligned", math.nan) for r in rs],
                "mean_ali": [r.get("mean_completeness_aligned", math.nan) for r in rs],
                "plan_p50_ms": float(np.median(plan)) if plan else math.nan,
                "registration_p50_ms": float(np.median(reg)) if reg else math.nan,
                "position_error_m": _quantiles(pos),
                "heading_error_deg": _quantiles(head),
                "position_error_after3_m": _quantiles(pos3),
                "heading_error_after3_deg": _quantiles(head3),
                "registration_outcomes": _summed([r.get("registration_outcomes") for r in rs]),
            }
        )
    return rows


def _summed(counts: Sequence[Mapping[str, int] | None]) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in counts:
        for k, v in (c or {}).items():
            out[k] = out.get(k, 0) + int(v)
    return out


def _outcomes(c: Mapping[str, int]) -> str:
    if not c or not sum(c.values()):
        return "–"
    return (
        f"{c.get('accepted_correct', 0)} / {c.get('accepted_wrong', 0)} / "
        f"{c.get('refused_correct', 0)} / {c.get('refused_wrong', 0)}"
    )


def markdown_table(
    records: Sequence[Mapping[str, Any]], paper: Mapping[str, Mapping[str, Any]] | None = None
) -> str:
    """The paper-style table (mean ± sample std [95 % CI], n) followed by the paired comparisons."""
    paired = tables.markdown_paired(records)
    shape = tables.markdown_shape_summary(records)
    out = tables.markdown_summary(records, paper) + (f"\n{shape}" if shape else "")
    out += f"\n{paired}" if paired else ""
    if any("final_completeness_aligned" in r for r in records):
        out += "\n" + registration_markdown(records, paper)
    frames = tables.markdown_frames(records)
    return out + (f"\n{frames}" if frames else "")


def registration_markdown(
    records: Sequence[Mapping[str, Any]], paper: Mapping[str, Mapping[str, Any]] | None = None
) -> str:
    """Completeness with the reconstruction rigidly aligned to the ground truth (%), mean ± sample std
    [95 % CI] over seeds (true and estimated frames are in the first table), and the pose error of the
    estimated object frame with the registration time."""

    lines = [
        "Reconstruction aligned to the ground truth by planar ICP before scoring (map consistency):",
        "",
        "| setting | method | n | final Comp, aligned (%) | mean Comp, aligned (%) |",
        "|---|---|---|---|---|",
    ]
    rows = registration_rows(records)
    for row in rows:
        lines.append(
            f"| {row['setting']} | {row['method']} | {row['n']} | "
            f"{format_summary(summarize(_finite(row['final_ali'])))} | "
            f"{format_summary(summarize(_finite(row['mean_ali'])))} |"
        )
    lines += [
        "",
        "Estimated object frame against the truth, median / p90 over iterations 1..K (and from iteration 4):",
        "",
        "| setting | method | position error (m) | heading error (°) | position error, k ≥ 4 (m)"
        " | heading error, k ≥ 4 (°) | registration p50 (ms) | registrations: accepted correct / wrong,"
        " refused correct / wrong |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        reg = row["registration_p50_ms"]
        lines.append(
            f"| {row['setting']} | {row['method']} | {_q(row['position_error_m'], 3)} | "
            f"{_q(row['heading_error_deg'], 1)} | {_q(row['position_error_after3_m'], 3)} | "
            f"{_q(row['heading_error_after3_deg'], 1)} | {'–' if math.isnan(reg) else f'{reg:.1f}'} | "
            f"{_outcomes(row['registration_outcomes'])} |"
        )
    lines += [
        "",
        f"A registration is correct within {CORRECT_M * 100:.0f} cm and {CORRECT_DEG:.0f}° of the true map"
        " pose (the simulator knows it: the true object pose composed with the anchor of the first"
        " fused frame).",
    ]
    return "\n".join(lines) + "\n"


#: Per-iteration curves a plot can show: (record key prefix, y label).
CURVES = {"completeness": "completeness (%)", "fscore": "F-score at 2 cm (%)"}


def plot_completeness(records: Sequence[Mapping[str, Any]], path: Path, kind: str = "completeness") -> Path:
    """``kind`` (completeness, or the F-score at 2 cm) vs iteration: the mean over seeds per method
    with a band of ± 1 sample SD (the spread of the runs, not an interval on the mean); one column per
    setting, rows true / estimated / aligned; written as ``path`` (PNG, 150 dpi) and as SVG beside it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    groups = tables.groups(records)
    settings = list(dict.fromkeys(s for s, _ in groups))
    methods = list(dict.fromkeys(m for _, m in groups))
    fig, axes = plt.subplots(
        3, len(settings), figsize=(4.2 * len(settings), 9.5), squeeze=False, sharey="row"
    )
    colors = plt.get_cmap("tab10")
    for col, setting in enumerate(settings):
        for row, (suffix, title) in enumerate(
            (("", "true frame"), ("_estimated", "estimated frame"), ("_aligned", "aligned"))
        ):
            ax = axes[row][col]
            key = kind + suffix
            for i, method in enumerate(methods):
                rs = groups.get((setting, method))
                if not rs or key not in rs[0]:
                    continue
                curves = np.array([r[key] for r in rs], dtype=float)
                k = np.arange(curves.shape[1])
                mu = curves.mean(axis=0)
                ax.plot(k, mu, color=colors(i), label=f"{method} (n={len(rs)})")
                if len(rs) > 1:  # one run has no spread to show
                    sd = curves.std(axis=0, ddof=1)
                    ax.fill_between(k, mu - sd, mu + sd, color=colors(i), alpha=0.2)
            ax.set_title(f"{setting} — {title}", fontsize=9)
            ax.set_xlabel("planning iteration")
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.grid(alpha=0.3)
            if col == 0:
                ax.set_ylabel(CURVES[kind])
    axes[0][0].legend(fontsize=8, loc="lower right", title="mean, band ± 1 SD", title_fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    fig.savefig(path.with_suffix(".svg"))
    plt.close(fig)
    return path


def write_plots(records: Sequence[Mapping[str, Any]], out: Path) -> dict[str, Path | list[Path]]:
    """completeness.png/.svg, fscore.png/.svg (records with the shape metrics) and advantage.png/.svg."""
    files: dict[str, Path | list[Path]] = {
        "plot": plot_completeness(records, out / "completeness.png"),
        "plot_svg": out / "completeness.svg",
    }
    if tables.has_shape(records):
        files["plot_fscore"] = plot_completeness(records, out / "fscore.png", "fscore")
    files["advantage"] = tables.plot_advantage(records, out / "advantage.png")
    return files


def _representative(results: Sequence[Any]) -> Any:
    """The run whose final completeness is the median of its group (lower median, ties by run order)."""
    order = sorted(range(len(results)), key=lambda i: (results[i].final_completeness, i))
    return results[order[(len(order) - 1) // 2]]


def write_plys(results: Sequence[Any], out_dir: Path) -> list[Path]:
    """One PLY per (setting, method): the representative run's revealed voxels (true object frame),
    coloured by the iteration that revealed them."""
    from mapping import colors_by_iteration, write_points_ply

    by_group: dict[tuple[str, str], list[Any]] = {}
    for res in results:
        if hasattr(res, "revealed_centers"):
            key = (str(res.labels.get("setting", "default")), str(res.labels.get("method", "run")))
            by_group.setdefault(key, []).append(res)
    paths = []
    for (setting, method), rs in by_group.items():
        rep = _representative(rs)
        n_it = len(rep.iterations)
        safe = "".join(c if c.isalnum() or c in "-_.=" else "_" for c in f"{setting}_{method}")
        path = out_dir / f"reconstruction_{safe}_seed{rep.seed}.ply"
        colors = colors_by_iteration(rep.revealed_iteration.astype(np.int64), n_it)
        paths.append(write_points_ply(path, rep.revealed_centers.astype(float), colors))
    return paths


#: what a setting label's numbers mean (the labels stay short; their units are said once under the table)
UNITS_NOTE = (
    "Units: q_c is the power spectral density of the white-noise acceleration (m²/s³), the same for "
    "the object's motion and the smoother's prior; σ is the position-fix standard deviation (m)."
)


def table_document(
    records: Sequence[Mapping[str, Any]],
    failed: Sequence[Mapping[str, Any]] = (),
    experiment: Mapping[str, Any] | None = None,
) -> str:
    """The whole ``table.md``: title, description, tables, failed runs and the preset's notes."""
    exp = experiment or {}
    table = markdown_table(records, exp.get("paper"))
    if failed:
        table += f"\n{len(failed)} run(s) failed and are excluded:\n\n" + "".join(
            f"- run {f['run']} ({f['setting']}, {f['method']}, seed {f['seed']}): {f['error']}\n"
            for f in failed
        )
    notes = "".join(f"\nNote: {n}\n" for n in exp.get("notes", []))
    if any("q_c" in str(r.get("setting", "")) for r in records):
        notes += f"\n{UNITS_NOTE}\n"
    return f"# {exp.get('name', 'episodes')}\n\n{exp.get('description', '')}\n\n{table}{notes}"


def write_report(
    out_dir: str | Path,
    results: Sequence[Any],
    config: SystemConfig | Mapping[str, Any],
    *,
    experiment: Mapping[str, Any] | None = None,
    failures: Sequence[Any] = (),
) -> dict[str, Path | list[Path]]:
    """Write results.json, completeness.png/.svg, fscore.png/.svg (F at 2 cm), advantage.png/.svg
    (paired differences, when there is a reference method to compare with), table.md, PLYs and
    config.toml into ``out_dir``.

    ``failures`` (``sim.runs.FailedRun`` or their records) are listed in results.json ("failed")
    and under the table; they take no part in any statistic.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    records = [_record(r) for r in results]
    failed = [_record(f) for f in failures]
    cfg_data = system_config_to_dict(config) if isinstance(config, SystemConfig) else dict(config)
    doc = {
        "schema_version": SCHEMA_VERSION,
        "experiment": dict(experiment or {}),
        "config": cfg_data,
        "runs": records,
        "failed": failed,
        "summary": tables.to_records(tables.summary_rows(records)),
        "paired": tables.to_records(tables.paired_rows(records)),
    }
    results_path, config_path, table_path = out / "results.json", out / "config.toml", out / "table.md"
    results_path.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
    config_path.write_text(to_toml(cfg_data))
    table_path.write_text(table_document(records, failed, experiment))
    files: dict[str, Path | list[Path]] = {
        "results": results_path,
        "config": config_path,
        "table": table_path,
    }
    if records:
        files.update(write_plots(records, out))
    files["ply"] = write_plys(results, out)
    log.info("report written to %s", out)
    return files
