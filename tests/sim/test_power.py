"""Seed counts for paired comparisons: the exact paired-t power against closed-form and independently
integrated values, the known n = 34 for δ/σ = 0.5, and the power table of a pilot's runs."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate, stats

from sim.power import default_endpoints, endpoint_value, markdown, pooled_rows, power_rows
from sim.stats import paired_t_power, paired_t_seeds, summarize, t_half_width

ROOT = Path(__file__).resolve().parents[2]


def power_by_integration(n: int, effect: float, alpha: float) -> float:
    """P(|Z + effect·√n| > t_c · √(V/df)), V ~ χ²_df, integrated over V with the normal CDF: the
    definition of the noncentral t, without scipy's nct."""
    df, nc = n - 1, effect * math.sqrt(n)
    tc = stats.t.ppf(1 - alpha / 2, df)

    def f(v: float) -> float:
        s = tc * math.sqrt(v / df)
        return float((stats.norm.sf(s - nc) + stats.norm.cdf(-s - nc)) * stats.chi2.pdf(v, df))

    value, _ = integrate.quad(f, 0.0, np.inf, limit=200)
    return float(value)


def test_power_is_alpha_without_an_effect() -> None:
    for n in (2, 5, 34, 200):
        assert paired_t_power(n, 0.0, 0.05) == pytest.approx(0.05, abs=1e-12)


@pytest.mark.parametrize(
    ("n", "effect", "alpha"), [(34, 0.5, 0.05), (10, 1.0, 0.05), (58, 3 / 8, 0.01), (3, 2.0, 0.1)]
)
def test_power_matches_the_noncentral_t_integrated_by_hand(n: int, effect: float, alpha: float) -> None:
    assert paired_t_power(n, effect, alpha) == pytest.approx(power_by_integration(n, effect, alpha), abs=1e-7)


def test_half_an_sd_needs_34_seeds_at_alpha_5_and_power_80() -> None:
    # The textbook value (G*Power, one-sample / paired t, two-tailed, d = 0.5: n = 34, power 0.8078).
    assert paired_t_seeds(2.0, 4.0, 0.05, 0.8) == 34
    assert paired_t_power(34, 0.5) == pytest.approx(0.8078, abs=5e-5)
    assert paired_t_power(33, 0.5) < 0.8 <= paired_t_power(34, 0.5)
    # The normal approximation (z_{α/2} + z_β)² / d² = 31.4 is a lower bound.
    assert (stats.norm.ppf(0.975) + stats.norm.ppf(0.8)) ** 2 / 0.25 < 34


@pytest.mark.parametrize(
    ("delta", "sigma", "n"), [(3, 4, 16), (3, 8, 58), (2, 8, 128), (3, 13, 150), (2, 13, 334)]
)
def test_seed_counts_are_minimal_and_scale_free(delta: float, sigma: float, n: int) -> None:
    assert paired_t_seeds(delta, sigma) == n
    assert paired_t_seeds(10 * delta, 10 * sigma) == n and paired_t_seeds(-delta, sigma) == n
    effect = delta / sigma
    assert paired_t_power(n, effect) >= 0.8 > paired_t_power(n - 1, effect)


def test_seed_count_edge_cases() -> None:
    assert paired_t_seeds(1.0, 0.0) == 2
    assert paired_t_seeds(0.01, 100.0, n_max=50) == 51
    for bad in (
        {"delta": 0.0, "sigma": 1.0},
        {"delta": 1.0, "sigma": -1.0},
        {"delta": 1.0, "sigma": math.nan},
    ):
        with pytest.raises(ValueError):
            paired_t_seeds(**bad)
    with pytest.raises(ValueError):
        paired_t_seeds(1.0, 1.0, power=1.0)


def test_half_width_is_that_of_the_summary_interval() -> None:
    x = np.random.default_rng(0).normal(3.0, 2.0, size=25)
    s = summarize(x)
    assert t_half_width(s.std, s.n) == pytest.approx(0.5 * (s.ci_high - s.ci_low), rel=1e-12)
    assert math.isnan(t_half_width(1.0, 1))


def pilot(n_seeds: int = 12) -> list[dict[str, object]]:
    rng = np.random.default_rng(4)
    runs: list[dict[str, object]] = []
    for setting in ("s1", "s2"):
        gain = {"s1": 2.0, "s2": 6.0}[setting]
        for seed in range(n_seeds):
            base = float(rng.uniform(40, 60))
            for method, shift in (("mc40", gain * rng.standard_normal() + 3.0), ("nonpredictive", 0.0)):
                curve = [0.0] + [base + shift + k for k in range(5)]
                runs.append(
                    {
                        "setting": setting,
                        "method": method,
                        "seed": seed,
                        "mean_completeness": float(np.mean(curve[1:])),
                        "fscore_2cm": [0.0] + [0.5 * v for v in curve[1:]],
                        "nested": {"auc": base + shift},
                        "metrics": {"fscore_curve": [0.0, base]},
                    }
                )
    return runs


def test_power_rows_from_a_pilot() -> None:
    runs = pilot()
    endpoints = default_endpoints(runs)
    assert endpoints == ["mean_completeness", "fscore_2cm", "metrics.fscore_curve"]
    rows = power_rows(runs, endpoints[:2], deltas=(2.0, 3.0), at_n=40)
    assert [(r.setting, r.a, r.b, r.endpoint) for r in rows] == [
        ("s1", "mc40", "nonpredictive", "mean_completeness"),
        ("s1", "mc40", "nonpredictive", "fscore_2cm"),
        ("s2", "mc40", "nonpredictive", "mean_completeness"),
        ("s2", "mc40", "nonpredictive", "fscore_2cm"),
    ]  # no tracking or mean in this pilot: those comparisons are left out
    for r in rows:
        va = {
            int(x["seed"]): endpoint_value(x, r.endpoint)
            for x in runs
            if (x["setting"], x["method"]) == (r.setting, "mc40")
        }  # type: ignore[call-overload]
        vb = {
            int(x["seed"]): endpoint_value(x, r.endpoint)
            for x in runs
            if (x["setting"], x["method"]) == (r.setting, "nonpredictive")
        }  # type: ignore[call-overload]
        d = np.array([va[s] - vb[s] for s in va])  # type: ignore[operator]
        assert r.n == 12 and r.sd_diff == pytest.approx(float(d.std(ddof=1)), rel=1e-12)
        assert r.seeds == {2.0: paired_t_seeds(2.0, r.sd_diff), 3.0: paired_t_seeds(3.0, r.sd_diff)}
        assert r.half_width == pytest.approx(t_half_width(r.sd_diff, 40))
    # The F-score curve is the completeness curve halved: half the SD.
    assert rows[1].sd_diff == pytest.approx(0.5 * rows[0].sd_diff)
    pooled = pooled_rows(rows)
    assert pooled[0]["sd_max"] == pytest.approx(rows[2].sd_diff)
    assert pooled[0]["seeds_max"][2.0] == rows[2].seeds[2.0]
    assert "| s2 | mc40 − nonpredictive | mean_completeness | 12 |" in markdown(rows)
    assert endpoint_value(runs[0], "nested.auc") is not None and endpoint_value(runs[0], "nested.x") is None


def test_experiment_power_prints_the_table_and_no_preset_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "results.json"
    path.write_text(json.dumps({"runs": pilot()}))
    cmd = [sys.executable, "-m", "bridge", "experiment"]
    ok = subprocess.run(
        [*cmd, "--power", str(path), "--delta", "2"], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert ok.returncode == 0, ok.stderr[-2000:]
    assert "| s1 | mc40 − nonpredictive | mean_completeness | 12 |" in ok.stdout and "δ = 2" in ok.stdout
    bad = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert (
        bad.returncode == 2 and bad.stderr.strip().count("\n") == 0 and "--preset is required" in bad.stderr
    )
