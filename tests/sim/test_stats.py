"""sim.stats against closed-form answers and scipy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as sps

from sim.stats import format_paired, format_summary, paired, summarize, wilcoxon_p


def test_summary_closed_form() -> None:
    s = summarize([1.0, 2.0, 3.0, 4.0])
    assert s.n == 4 and s.mean == 2.5
    assert s.std == pytest.approx(math.sqrt(5.0 / 3.0), rel=1e-14)  # sum of squares 5, ddof = 1
    half = 3.182446305284263 * math.sqrt(5.0 / 3.0) / 2.0  # t_{0.975, 3} (tables)
    assert s.ci_low == pytest.approx(2.5 - half, rel=1e-12)
    assert s.ci_high == pytest.approx(2.5 + half, rel=1e-12)


def test_single_value_has_no_spread() -> None:
    s = summarize([7.0])
    assert s.n == 1 and s.mean == 7.0
    assert math.isnan(s.std) and math.isnan(s.ci_low) and math.isnan(s.ci_high)
    assert format_summary(s) == "7.0 (n = 1)"
    assert s.to_record()["std"] is None
    assert summarize([]).n == 0 and format_summary(summarize([])) == "–"


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-100, 100), min_size=2, max_size=30))
def test_interval_matches_scipy(values: list[float]) -> None:
    s = summarize(values)
    a = np.asarray(values)
    assert s.std == pytest.approx(float(np.std(a, ddof=1)), abs=1e-9)
    if s.std > 1e-9:
        lo, hi = sps.t.interval(0.95, len(a) - 1, loc=a.mean(), scale=sps.sem(a))
        assert s.ci_low == pytest.approx(lo, abs=1e-9) and s.ci_high == pytest.approx(hi, abs=1e-9)


def test_wilcoxon_exact_closed_form() -> None:
    # All five differences positive: the exact two-sided p is 2 / 2^5.
    assert wilcoxon_p([1.0, 2.0, 3.0, 4.0, 5.0]) == pytest.approx(2.0 / 32.0, rel=1e-12)
    # Ranks 1..6 with signs +,-,+,-,+,+: T+ = 1 + 3 + 5 + 6 = 15 -> the value scipy gives.
    d = [1.0, -2.0, 3.0, -4.0, 5.0, 6.0]
    assert wilcoxon_p(d) == pytest.approx(float(sps.wilcoxon(d).pvalue), rel=1e-12)
    assert wilcoxon_p([0.0, 0.0, 0.0]) == 1.0
    assert math.isnan(wilcoxon_p([]))


def test_paired_uses_common_seeds_and_sign() -> None:
    a = {0: 70.0, 1: 65.0, 2: 80.0, 3: 60.0, 9: 1.0}
    b = {0: 60.0, 1: 66.0, 2: 70.0, 3: 50.0}
    p = paired(a, b)
    assert p.n == 4 and p.n_better == 3 and p.n_worse == 1
    assert p.mean_diff == pytest.approx((10 - 1 + 10 + 10) / 4)
    d = np.array([10.0, -1.0, 10.0, 10.0])
    assert p.std_diff == pytest.approx(float(d.std(ddof=1)))
    assert p.p_wilcoxon == pytest.approx(float(sps.wilcoxon(d).pvalue))
    assert p.ci_low < p.mean_diff < p.ci_high
    assert format_paired(p).startswith("+7.2 [")
    assert paired(b, a).mean_diff == pytest.approx(-p.mean_diff)
