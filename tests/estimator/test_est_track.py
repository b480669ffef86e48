"""The measurement checks of ``estimator.track``: closed-form gate threshold and innovation, duplicates,
the noise floor, time jumps and the restart rule, out-of-order fixes inside the window, and that a
refused fix changes nothing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimator import Belief, SmootherConfig
from estimator.errors import ConfigError, InvalidMeasurementError
from estimator.sequence import SeqVerdict
from estimator.track import Action, Stamped, Track, TrackPolicy, chi2_threshold, consistent, innovation

CFG = SmootherConfig(backend="kalman")


def _track(**policy: object) -> Track:
    return Track(CFG, TrackPolicy(**policy))  # type: ignore[arg-type]


def _state(track: Track) -> tuple[float, list[float], list[list[float]], int]:
    assert track.smoother is not None and track.smoother.latest is not None
    b = track.smoother.latest
    return b.t, b.mean.tolist(), b.cov.tolist(), len(track.recent)


def test_gate_threshold_is_the_chi_square_quantile_on_two_dof() -> None:
    for p in (0.5, 0.9, 0.9999):
        x = chi2_threshold(p)
        assert math.isclose(1.0 - math.exp(-x / 2.0), p, rel_tol=1e-12)  # the 2-dof CDF at x is p
    assert math.isclose(chi2_threshold(0.9999), 18.420680743952367, rel_tol=1e-12)
    for bad in (0.0, 1.0, -0.1, float("nan"), True):
        with pytest.raises(ConfigError):
            chi2_threshold(bad)  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        TrackPolicy(gate_p=1.0)


def test_a_fix_just_inside_the_gate_passes_and_just_outside_is_refused() -> None:
    # After one fix (sigma s) at t = 0 the position variance is 1 / (1 / init_pos_var + 1 / s^2); a second
    # fix at the same time has S = that + s^2 per axis, so d2 = dx^2 / S for an offset dx along x.
    s = 0.1
    p_pos = 1.0 / (1.0 / CFG.init_pos_var + 1.0 / s**2)
    S = p_pos + s**2
    gate = chi2_threshold(0.9999)
    for scale, ok in ((1.0 - 1e-6, True), (1.0 + 1e-6, False)):
        track = _track()
        assert track.offer(track.stamped(0.0, [0.0, 0.0], s)).accepted
        before = _state(track)
        dx = scale * math.sqrt(gate * S)
        out = track.offer(track.stamped(0.0, [dx, 0.0], s))
        assert out.accepted is ok
        if not ok:
            assert out.verdict.reason == "outlier" and "1 of 3 to restart" in out.verdict.message
            assert _state(track) == before  # nothing changed


def test_innovation_matches_a_hand_computed_kalman_step() -> None:
    b = Belief(t=10.0, mean=np.array([1.0, 2.0, 0.5, 0.0]), cov=np.diag([0.04, 0.04, 0.01, 0.01]))
    track = Track(CFG)
    inn = innovation(b, track.stamped(11.0, [1.8, 2.0], 0.1), 0.01)
    # predicted position (1.5, 2), its variance 0.04 + 0.01 + 0.01/3 + 0.01 (R), offset 0.3
    s2 = 0.04 + 0.01 + 0.01 / 3.0 + 0.01
    assert math.isclose(inn.d2, 0.3**2 / s2, rel_tol=1e-12) and inn.posterior_ok
    assert innovation(b, track.stamped(11.0, [1e9, 2.0], 0.1), 0.01).d2 > chi2_threshold(0.9999)
    assert not innovation(b, track.stamped(11.0, [1e9, 2.0], 0.1), 0.01, max_abs_coord_m=1e6).posterior_ok
    late = innovation(b, track.stamped(9.0, [0.5, 2.0], 0.1), 0.01)  # backward: still on the track
    assert late.d2 < 1.0


def test_duplicates_are_refused_per_source_and_change_nothing() -> None:
    track = _track()
    for k in range(3):
        assert track.offer(track.stamped(0.1 * k, [0.01 * k, 0.0]), "a", k).accepted
    before = _state(track)
    out = track.offer(track.stamped(0.3, [0.03, 0.0]), "a", 1)
    assert not out.accepted and out.verdict.reason == "duplicate"
    assert _state(track) == before
    assert track.offer(track.stamped(0.3, [0.03, 0.0]), "b", 1).accepted  # another source's seq 1
    filled = track.offer(track.stamped(0.4, [0.04, 0.0]), "a", 5)
    assert filled.accepted and track.seqs.missed == 2  # 3 and 4 skipped
    late = track.offer(track.stamped(0.35, [0.035, 0.0]), "a", 3)
    assert late.accepted and late.verdict.seq is SeqVerdict.FILLED and track.seqs.missed == 1


def test_noise_floor_and_malformed_fixes() -> None:
    track = _track(min_sigma_m=1e-4)
    assert track.offer(track.stamped(0.0, [0.0, 0.0], 1e-4)).accepted  # exactly the floor passes
    before = _state(track)
    for sigma, cov in ((1e-5, None), (None, np.diag([0.01, 1e-12]))):
        out = track.offer(track.stamped(0.1, [0.0, 0.0], sigma, cov))
        assert out.verdict.reason == "sigma_floor" and _state(track) == before
    for bad in (([np.nan, 0.0], None), ([0.0], None), ([0.0, 0.0], -1.0)):
        with pytest.raises(InvalidMeasurementError):
            track.stamped(0.1, *bad)


def test_consistent_time_jumps_restart_the_track() -> None:
    track = _track(max_time_jump_s=60.0, restart_after=3)
    for k in range(5):
        assert track.offer(track.stamped(0.1 * k, [0.0, 0.0])).accepted
    before = _state(track)
    msgs = []
    for k in range(2):
        out = track.offer(track.stamped(3600.0 + k, [0.5 * k, 0.0]))
        assert out.verdict.reason == "time_jump" and not out.accepted and _state(track) == before
        msgs.append(out.verdict.message)
    assert "1 of 3" in msgs[0] and "2 of 3" in msgs[1]
    out = track.offer(track.stamped(3602.0, [1.0, 0.0]))
    assert out.verdict.action is Action.RESTART and out.verdict.reason == "time_jump"
    assert out.belief is not None and out.belief.t == 3602.0
    assert [m.t_s for m in track.recent] == [3600.0, 3601.0, 3602.0]  # started from the streak alone
    # a fresh track fed the same three fixes is the same state
    twin = _track()
    for k in range(3):
        twin.offer(twin.stamped(3600.0 + k, [0.5 * k, 0.0]))
    assert _state(twin) == _state(track)


def test_inconsistent_jumps_and_a_passing_fix_end_the_streak() -> None:
    track = _track(restart_after=3)
    assert track.offer(track.stamped(0.0, [0.0, 0.0])).accepted
    track.offer(track.stamped(3600.0, [0.0, 0.0]))
    track.offer(track.stamped(3601.0, [500.0, 0.0]))  # far from the one before: a new streak of one
    assert len(track.jumped) == 1
    assert track.offer(track.stamped(0.1, [0.0, 0.0])).accepted  # a passing fix ends it
    assert track.jumped == []


def test_consistent_outliers_restart_the_track_at_the_new_place() -> None:
    track = _track(restart_after=3)
    for k in range(5):
        assert track.offer(track.stamped(0.1 * k, [0.0, 0.0])).accepted
    reasons = [track.offer(track.stamped(0.5 + 0.1 * k, [50.0, 0.0])).verdict for k in range(3)]
    assert [v.action for v in reasons] == [Action.REJECT, Action.REJECT, Action.RESTART]
    assert reasons[-1].reason == "outlier"
    assert track.smoother is not None and track.smoother.latest is not None
    assert abs(track.smoother.latest.mean[0] - 50.0) < 0.1


def test_an_out_of_order_fix_inside_the_window_is_inserted_at_its_time() -> None:
    times = [0.0, 1.0, 2.0, 3.0, 1.5]
    xs = [0.0, 0.1, 0.2, 0.3, 0.15]
    late = _track()
    for t, x in zip(times, xs, strict=True):
        assert late.offer(late.stamped(t, [x, 0.0])).accepted
    ordered = _track()
    for t, x in sorted(zip(times, xs, strict=True)):
        ordered.offer(ordered.stamped(t, [x, 0.0]))
    assert late.smoother is not None and ordered.smoother is not None
    a, b = late.smoother.latest, ordered.smoother.latest
    assert a is not None and b is not None and a.t == b.t == 3.0
    np.testing.assert_allclose(a.mean, b.mean, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.cov, b.cov, rtol=0, atol=1e-9)


def test_a_fix_older_than_the_window_is_refused_too_old_and_changes_nothing() -> None:
    track = Track(SmootherConfig(backend="isam2", window=3), TrackPolicy())
    for k in range(6):
        assert track.offer(track.stamped(float(k), [0.1 * k, 0.0])).accepted
    before = _state(track)
    out = track.offer(track.stamped(0.5, [0.05, 0.0]))
    assert not out.accepted and out.verdict.reason == "too_old"
    assert _state(track) == before


def test_the_gate_off_accepts_what_the_gate_refuses() -> None:
    track = _track(gate_p=None)
    assert track.offer(track.stamped(0.0, [0.0, 0.0])).accepted
    assert track.offer(track.stamped(0.1, [50.0, 0.0])).accepted


def test_consistent_needs_forward_time_inside_the_gap_and_the_gate() -> None:
    track = Track(CFG)
    gate = chi2_threshold(0.9999)

    def fix(t: float, x: float) -> Stamped:
        return track.stamped(t, [x, 0.0])

    line = [fix(3600.0 + k, 0.5 * k) for k in range(3)]
    assert consistent(line, CFG, gate, 60.0)
    assert not consistent([line[0], fix(3601.0, 500.0), line[2]], CFG, gate, 60.0)  # one is far off
    assert not consistent([line[0], fix(3500.0, 0.5)], CFG, gate, 60.0)  # time goes back
    assert not consistent([line[0], fix(3700.0, 0.5)], CFG, gate, 60.0)  # a jump between them too
    assert not consistent([], CFG, gate, 60.0)
