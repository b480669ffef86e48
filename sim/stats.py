"""Statistics for experiment tables: sample summaries and paired comparisons by seed (pure functions).

``summarize`` gives mean, sample std (ddof = 1), n and a 95 % t confidence interval of the mean;
``paired`` compares two methods run on the same seeds: the per-seed difference, its mean with a 95 %
t interval, and the two-sided Wilcoxon signed-rank p-value (scipy). With n = 1 the spread, the
interval and the test are undefined and come back as NaN (tables print "n = 1").
``paired_t_power`` / ``paired_t_seeds`` / ``t_half_width`` plan how many seeds a paired comparison
needs: exact two-sided paired-t power from the noncentral t distribution (scipy.stats.nct).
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


def paired_t_power(n: int, effect: float, alpha: float = 0.05) -> float:
    """Power of the two-sided paired t test with ``n`` pairs for a standardized effect ``effect`` =
    δ/σ (σ: the SD of the paired differences): P(|T| > t_{1-α/2, n-1}) where T follows the noncentral
    t with n - 1 degrees of freedom and noncentrality ``effect·√n``. Equals ``alpha`` at effect 0."""
    from scipy import stats

    if n < 2:
        raise ValueError(f"paired t power needs n >= 2 pairs, got {n}")
    df, nc = n - 1, float(effect) * math.sqrt(n)
    t_crit = float(stats.t.ppf(1.0 - alpha / 2.0, df))
    return float(stats.nct.sf(t_crit, df, nc) + stats.nct.cdf(-t_crit, df, nc))


def paired_t_seeds(
    delta: float, sigma: float, alpha: float = 0.05, power: float = 0.8, n_max: int = 100_000
) -> int:
    """Smallest number of paired seeds n >= 2 whose two-sided paired t test at level ``alpha``
    detects a true mean difference ``delta`` with probability >= ``power``, when the paired
    differences have SD ``sigma`` (exact noncentral t, n iterated from a normal-approximation start).
    ``n_max`` + 1 when even ``n_max`` is not enough (σ = 0 with δ ≠ 0 needs 2)."""
    from scipy import stats

    if not (0.0 < alpha < 1.0 and alpha / 2.0 < power < 1.0):
        raise ValueError(f"need 0 < alpha < 1 and alpha/2 < power < 1, got alpha {alpha}, power {power}")
    if not (math.isfinite(delta) and math.isfinite(sigma) and sigma >= 0.0 and delta != 0.0):
        raise ValueError(f"need a finite delta != 0 and sigma >= 0, got delta {delta}, sigma {sigma}")
    if sigma == 0.0:
        return 2
    effect = abs(delta) / sigma
    z = float(stats.norm.ppf(1.0 - alpha / 2.0) + stats.norm.ppf(power))
    # The normal approximation never overestimates n, so start a little below it and step up.
    n = max(2, int((z / effect) ** 2) - 2)
    while n <= n_max:
        if paired_t_power(n, effect, alpha) >= power:
            while n > 2 and paired_t_power(n - 1, effect, alpha) >= power:
                n -= 1  # (safety: the start was already low enough)
            return n
        n += 1
    return n_max + 1


def t_half_width(sigma: float, n: int, confidence: float = CONFIDENCE) -> float:
    """Half-width of the ``confidence`` t interval of a mean of ``n`` values with SD ``sigma``."""
    from scipy import stats

    if n < 2:
        return math.nan
    return float(stats.t.ppf(0.5 + confidence / 2.0, n - 1)) * sigma / math.sqrt(n)
