"""Statistics for experiment tables: sample summaries and paired comparisons by seed (pure functions).

``summarize`` gives mean, sample std (ddof = 1), n and a 95 % t confidence interval of the mean;
``paired`` compares two methods run on the same seeds: the per-seed difference, its mean with a 95 %
t interval, and the two-sided Wilcoxon signed-rank p-value (scipy). With n = 1 the spread, the
interval and the test are undefined and come back as NaN (tables print "n = 1").
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

CONFIDENCE = 0.95


@dataclass(frozen=True)
class Summary:
    """Mean, sample std (ddof = 1), n and the 95 % t interval of the mean (NaN where undefined)."""

    n: int
    mean: float
    std: float
    ci_low: float
    ci_high: float

    def to_record(self) -> dict[str, float | int | None]:
        return {k: _json(v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class Paired:
    """``a - b`` paired by seed: mean difference, its sample std and 95 % t interval, the Wilcoxon
    signed-rank p-value (two-sided) and how many seeds favour each side."""

    n: int
    mean_diff: float
    std_diff: float
    ci_low: float
    ci_high: float
    p_wilcoxon: float
    n_better: int
    n_worse: int

    def to_record(self) -> dict[str, float | int | None]:
        return {k: _json(v) for k, v in self.__dict__.items()}


def _json(v: float | int) -> float | int | None:
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _t_interval(mean: float, std: float, n: int) -> tuple[float, float]:
    from scipy import stats

    if n < 2 or not math.isfinite(std):
        return math.nan, math.nan
    half = float(stats.t.ppf(0.5 + CONFIDENCE / 2.0, n - 1)) * std / math.sqrt(n)
    return mean - half, mean + half


def summarize(values: Sequence[float] | np.ndarray) -> Summary:
    """Summary of ``values`` (n >= 1; an empty sequence gives n = 0 and NaNs)."""
    a = np.asarray(values, dtype=float)
    n = int(a.size)
    if n == 0:
        return Summary(0, math.nan, math.nan, math.nan, math.nan)
    mean = float(a.mean())
    std = float(a.std(ddof=1)) if n > 1 else math.nan
    lo, hi = _t_interval(mean, std, n)
    return Summary(n, mean, std, lo, hi)


def wilcoxon_p(diff: Sequence[float] | np.ndarray) -> float:
    """Two-sided Wilcoxon signed-rank p-value of paired differences (zeros dropped, as scipy's default
    ``zero_method="wilcox"``); 1.0 when every difference is zero, NaN when n < 1."""
    from scipy import stats

    d = np.asarray(diff, dtype=float)
    if d.size == 0:
        return math.nan
    if not np.any(d != 0.0):
        return 1.0
    return float(stats.wilcoxon(d, zero_method="wilcox", alternative="two-sided").pvalue)


def paired(a: Mapping[int, float], b: Mapping[int, float]) -> Paired:
    """Compare ``a`` and ``b`` (value by seed) on the seeds both have: ``a - b``."""
    seeds = sorted(set(a) & set(b))
    d = np.array([a[s] - b[s] for s in seeds], dtype=float)
    s = summarize(d)
    return Paired(
        n=s.n,
        mean_diff=s.mean,
        std_diff=s.std,
        ci_low=s.ci_low,
        ci_high=s.ci_high,
        p_wilcoxon=wilcoxon_p(d),
        n_better=int(np.sum(d > 0)),
        n_worse=int(np.sum(d < 0)),
    )


def format_summary(s: Summary, digits: int = 1) -> str:
    """``mean ± std [lo, hi]``, or ``mean (n = 1)``, or ``–`` without data."""
    if s.n == 0:
        return "–"
    if s.n == 1:
        return f"{s.mean:.{digits}f} (n = 1)"
    return f"{s.mean:.{digits}f} ± {s.std:.{digits}f} [{s.ci_low:.{digits}f}, {s.ci_high:.{digits}f}]"


def format_paired(p: Paired, digits: int = 1) -> str:
    """``+Δ [lo, hi], p = …, better/worse`` for a paired-difference table cell."""
    if p.n == 0:
        return "–"
    if p.n == 1:
        return f"{p.mean_diff:+.{digits}f} (n = 1)"
    return (
        f"{p.mean_diff:+.{digits}f} [{p.ci_low:+.{digits}f}, {p.ci_high:+.{digits}f}], "
        f"p = {p.p_wilcoxon:.3g}, {p.n_better}/{p.n_worse}"
    )
