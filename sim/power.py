"""How many seeds a pre-stated comparison needs, from a pilot's ``results.json`` (pure functions).

Per setting and comparison (``COMPARISONS``: mc40 against nonpredictive, tracking and mean, where the
pilot ran both) and per endpoint: the paired differences by seed, their mean and SD, the seeds a
two-sided paired t test needs to detect each δ at the given α and power (``sim.stats.paired_t_seeds``)
and the 95 % interval half-width at a given number of seeds (``sim.stats.t_half_width``).

An endpoint is a field of a run record, a dotted path into nested tables allowed (``a.b``): a number
is used as it is; a list is a per-iteration curve (iterations 0..K, like ``completeness``) whose
area is its mean over iterations 1..K, the rule of ``mean_completeness`` (the area under the
completeness curve). ``default_endpoints`` adds to ``mean_completeness`` every per-iteration field
whose name contains "fscore" or "f_score", whatever else it is called, at the top level of a run or
one table down (``fscore.2cm``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim.stats import paired_t_seeds, t_half_width

COMPARISONS: tuple[tuple[str, str], ...] = (("mc40", "nonpredictive"), ("mc40", "tracking"), ("mc40", "mean"))
PRIMARY = "mean_completeness"


@dataclass(frozen=True)
class PowerRow:
    """One (setting, a - b, endpoint): pilot n, mean and SD of the paired differences, the seeds needed
    per δ (``seeds[δ]``) and the 95 % half-width at ``at_n`` seeds (points)."""

    setting: str
    a: str
    b: str
    endpoint: str
    n: int
    mean_diff: float
    sd_diff: float
    seeds: Mapping[float, int]
    at_n: int
    half_width: float


def endpoint_value(record: Mapping[str, Any], endpoint: str) -> float | None:
    """The endpoint of one run (module docstring), or None when the run does not have it."""
    value: Any = record
    for key in endpoint.split("."):
        if not isinstance(value, Mapping) or key not in value:
            return None
        value = value[key]
    if isinstance(value, list):
        curve = [v for v in value[1:] if isinstance(v, int | float)]
        if len(curve) != len(value) - 1 or not curve:
            return None
        value = float(np.mean(curve))
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return None
    return float(value)


def default_endpoints(records: Iterable[Mapping[str, Any]]) -> list[str]:
    """``mean_completeness`` and every per-iteration F-score curve the records have."""
    found: dict[str, None] = {PRIMARY: None}

    def fscore(name: str) -> bool:
        return "fscore" in name.lower() or "f_score" in name.lower()

    for r in records:
        for key, value in r.items():
            if isinstance(value, list) and fscore(key):
                found[key] = None
            elif isinstance(value, Mapping):
                for sub, inner in value.items():
                    if isinstance(inner, list) and (fscore(key) or fscore(str(sub))):
                        found[f"{key}.{sub}"] = None
    return list(found)


def _by_seed(
    records: Sequence[Mapping[str, Any]], setting: str, method: str, endpoint: str
) -> dict[int, float]:
    out: dict[int, float] = {}
    for r in records:
        if r.get("setting") == setting and r.get("method") == method:
            v = endpoint_value(r, endpoint)
            if v is not None:
                out[int(r["seed"])] = v
    return out


def power_rows(
    records: Sequence[Mapping[str, Any]],
    endpoints: Sequence[str],
    deltas: Sequence[float] = (2.0, 3.0),
    at_n: int = 30,
    alpha: float = 0.05,
    power: float = 0.8,
    comparisons: Sequence[tuple[str, str]] = COMPARISONS,
) -> list[PowerRow]:
    """A ``PowerRow`` per (setting, comparison, endpoint) with at least 2 paired seeds."""
    settings = list(dict.fromkeys(str(r.get("setting", "default")) for r in records))
    rows = []
    for setting in settings:
        for a, b in comparisons:
            for endpoint in endpoints:
                va, vb = _by_seed(records, setting, a, endpoint), _by_seed(records, setting, b, endpoint)
                d = np.array([va[s] - vb[s] for s in sorted(set(va) & set(vb))])
                if d.size < 2:
                    continue
                sd = float(d.std(ddof=1))
                seeds = {float(x): paired_t_seeds(x, sd, alpha, power) for x in deltas}
                rows.append(
                    PowerRow(
                        setting,
                        a,
                        b,
                        endpoint,
                        int(d.size),
                        float(d.mean()),
                        sd,
                        seeds,
                        at_n,
                        t_half_width(sd, at_n),
                    )
                )
    return rows


def pooled_rows(rows: Sequence[PowerRow], alpha: float = 0.05, power: float = 0.8) -> list[dict[str, Any]]:
    """Per (comparison, endpoint) over the settings: the median and the largest SD and the seeds each
    needs per δ (the plan takes the largest: every setting then has its power)."""
    keys = list(dict.fromkeys((r.a, r.b, r.endpoint) for r in rows))
    out = []
    for a, b, endpoint in keys:
        sel = [r for r in rows if (r.a, r.b, r.endpoint) == (a, b, endpoint)]
        sds = np.array([r.sd_diff for r in sel])
        deltas = list(sel[0].seeds)
        med, top = float(np.median(sds)), float(sds.max())
        out.append(
            {
                "a": a,
                "b": b,
                "endpoint": endpoint,
                "settings": len(sel),
                "sd_median": med,
                "sd_max": top,
                "seeds_median": {x: paired_t_seeds(x, med, alpha, power) for x in deltas},
                "seeds_max": {x: paired_t_seeds(x, top, alpha, power) for x in deltas},
            }
        )
    return out


def markdown(rows: Sequence[PowerRow], alpha: float = 0.05, power: float = 0.8) -> str:
    """The per-setting table and the pooled one, as Markdown."""
    if not rows:
        return "no comparison with at least 2 paired seeds (methods mc40 and nonpredictive/tracking/mean)\n"
    deltas = list(rows[0].seeds)
    at_n = rows[0].at_n
    head = " | ".join(f"seeds for δ = {x:g}" for x in deltas)
    lines = [
        f"Paired t, two-sided α = {alpha:g}, power {power:g}; differences a − b in points, by seed.",
        "",
        f"| setting | a − b | endpoint | pilot n | mean diff | SD diff | {head} | ±95 % at n = {at_n} |",
        "|---|---|---|---|---|---|" + "---|" * len(deltas) + "---|",
    ]
    for r in rows:
        need = " | ".join(str(r.seeds[x]) for x in deltas)
        lines.append(
            f"| {r.setting} | {r.a} − {r.b} | {r.endpoint} | {r.n} | {r.mean_diff:+.1f} | {r.sd_diff:.1f} "
            f"| {need} | ±{r.half_width:.1f} |"
        )
    lines += [
        "",
        "Over the settings (the plan takes the largest SD):",
        "",
        "| a − b | endpoint | settings | SD median | SD max | "
        + " | ".join(f"seeds δ = {x:g} (median / max SD)" for x in deltas)
        + " |",
        "|---|---|---|---|---|" + "---|" * len(deltas),
    ]
    for p in pooled_rows(rows, alpha, power):
        need = " | ".join(f"{p['seeds_median'][x]} / {p['seeds_max'][x]}" for x in deltas)
        lines.append(
            f"| {p['a']} − {p['b']} | {p['endpoint']} | {p['settings']} | {p['sd_median']:.1f} "
            f"| {p['sd_max']:.1f} | {need} |"
        )
    return "\n".join(lines) + "\n"
