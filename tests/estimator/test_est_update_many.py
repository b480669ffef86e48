"""One smoother update for several fixes (``Smoother.update_many``) and the gate carried past held fixes
(``Track.defer`` / ``flush``, ``estimator.gate``): real GTSAM, against one update per fix.

In-order fixes fused in one update end in the belief of one update per fix to 1e-9 (mean, covariance,
the heading chain, the window), whatever the batch size (more new times than the window is cut into
updates the fixed-lag smoother can marginalize); one fix, out-of-order fixes, a robust loss and pose
tracking go one update per fix, bit for bit. The carried gate refuses the same outliers as the gate
against the smoother's belief after every fix."""

from __future__ import annotations

import numpy as np
import pytest
from est_helpers import GTSAM_BACKENDS

from estimator import Belief, SmootherConfig, make_smoother
from estimator.errors import ConfigError
from estimator.gate import new_time_chunks
from estimator.measurements import Fix
from estimator.track import Action, Stamped, Track, TrackPolicy


def _fixes(n: int, seed: int, speed: float = 0.5) -> list[tuple[float, Fix]]:
    """``n`` fixes at 100 Hz with a repeated time every 7th (two sources) and a full covariance every 5th."""
    rng = np.random.default_rng(seed)
    out: list[tuple[float, Fix]] = []
    t = 0.0
    for k in range(n):
        t = t if k % 7 == 3 else round(t + 0.01, 10)
        xy = np.array([speed * t + rng.normal(0, 0.05), 1.0 + rng.normal(0, 0.05)])
        cov = np.array([[0.012, 0.003], [0.003, 0.009]]) if k % 5 == 2 else None
        out.append((t, Fix(xy=xy, sigma_m=0.1, cov=cov)))
    return out


def _close(a: Belief, b: Belief) -> None:
    assert a.t == b.t
    np.testing.assert_allclose(a.mean, b.mean, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.cov, b.cov, rtol=0, atol=1e-9)
    assert abs(a.prev_heading_rad - b.prev_heading_rad) < 1e-9 and abs(a.heading_rad - b.heading_rad) < 1e-9


def _same(a: Belief, b: Belief) -> None:
    assert a.t == b.t and a.prev_heading_rad == b.prev_heading_rad
    assert np.array_equal(a.mean, b.mean) and np.array_equal(a.cov, b.cov)


@pytest.mark.parametrize("backend", GTSAM_BACKENDS)
@pytest.mark.parametrize("speed", [0.5, 0.02])  # 0.02 m/s: below min_speed_mps, the heading falls back
def test_update_many_equals_one_update_per_fix(backend: str, speed: float) -> None:
    cfg = SmootherConfig(backend=backend)
    one, many = make_smoother(cfg), make_smoother(cfg)
    fixes = _fixes(258, seed=3, speed=speed)
    for t, f in fixes[:2]:
        one.update(t, f.xy, f.sigma_m, cov=f.cov)
        many.update(t, f.xy, f.sigma_m, cov=f.cov)
    i = 2
    for n in [2, 5, 9, 10, 24, 3, 64, 1, 40, 8, 30, 60]:  # 24 and 64: cut by the window (10 states)
        batch = fixes[i : i + n]
        i += n
        for t, f in batch:
            want = one.update(t, f.xy, f.sigma_m, cov=f.cov)
        _close(many.update_many(batch), want)
        assert many.window_start == one.window_start and many.n_updates == one.n_updates
    assert i == len(fixes)
    # afterwards a late fix inside the window is inserted as usual, from the same checkpoint
    t_late = fixes[-1][0] - 0.035
    _close(many.update(t_late, [0.3, 1.0]), one.update(t_late, [0.3, 1.0]))


@pytest.mark.parametrize(
    "cfg, late",
    [
        (SmootherConfig(), True),  # a fix earlier than the latest: one update at a time
        (SmootherConfig(robust="huber"), False),  # not linear: one update at a time
        (SmootherConfig(backend="kalman"), False),  # no batched core: one update at a time
    ],
)
def test_what_cannot_be_fused_goes_one_update_at_a_time_bit_for_bit(cfg: SmootherConfig, late: bool) -> None:
    one, many = make_smoother(cfg), make_smoother(cfg)
    fixes = _fixes(40, seed=5)
    for t, f in fixes[:20]:
        one.update(t, f.xy, f.sigma_m, cov=f.cov)
        many.update(t, f.xy, f.sigma_m, cov=f.cov)
    batch = fixes[20:]
    if late:
        batch = [batch[0], (fixes[15][0], batch[1][1]), *batch[2:]]
    for t, f in batch:
        want = one.update(t, f.xy, f.sigma_m, cov=f.cov)
    _same(many.update_many(batch), want)
    single = make_smoother(cfg), make_smoother(cfg)  # and one fix is exactly ``update``
    for s in single:
        s.update(0.0, [0.0, 0.0])
    fix = Fix(xy=np.array([0.05, 0.0]), sigma_m=0.1)
    _same(single[0].update_many([(0.1, fix)]), single[1].update(0.1, [0.05, 0.0]))


def test_pose_tracking_fixes_go_one_update_at_a_time_bit_for_bit() -> None:
    one, many = make_smoother(SmootherConfig()), make_smoother(SmootherConfig())
    for s in (one, many):
        for k in range(5):
            s.update(0.1 * k, [0.05 * k, 0.0])
        s.update_pose(0.4, [0.2, 0.0, 0.01], np.diag([1e-4, 1e-4, 1e-3]))
    batch = [(0.1 * k, Fix(xy=np.array([0.05 * k, 0.001 * k]), sigma_m=0.1)) for k in range(5, 9)]
    for t, f in batch:
        want = one.update(t, f.xy)
    got = many.update_many(batch)
    assert got.pose_tracking and np.array_equal(got.full_mean, want.full_mean)
    assert np.array_equal(got.full_cov, want.full_cov)


def test_chunks_add_at_most_the_given_number_of_new_times() -> None:
    class E:
        def __init__(self, t: float) -> None:
            self.t = t

    times = [1.0, 1.0, 2.0, 3.0, 3.0, 4.0, 5.0, 6.0, 6.0]
    chunks = new_time_chunks([E(t) for t in times], 1.0, 2)
    assert [[e.t for e in c] for c in chunks] == [[1.0, 1.0, 2.0, 3.0, 3.0], [4.0, 5.0], [6.0, 6.0]]


def _stamped(track: Track, t: float, x: float, y: float) -> Stamped:
    return track.stamped(t, (x, y))


def test_the_carried_gate_refuses_what_the_gate_after_every_update_refuses() -> None:
    policy = TrackPolicy(gate_p=0.99)
    cfg = SmootherConfig()
    each, held = Track(cfg, policy), Track(cfg, policy)
    rng = np.random.default_rng(11)
    stream = [(0.01 * k, 0.4 * 0.01 * k + rng.normal(0, 0.1), rng.normal(0, 0.1)) for k in range(120)]
    stream[40] = (stream[40][0], stream[40][1] + 1.5, stream[40][2])  # outliers
    stream[77] = (stream[77][0], stream[77][1], stream[77][2] - 2.0)
    verdicts: dict[str, list[Action]] = {"each": [], "held": []}
    for k, (t, x, y) in enumerate(stream):
        m_each, m_held = _stamped(each, t, x, y), _stamped(held, t, x, y)
        v = each.check(m_each)
        verdicts["each"].append(v.action)
        if v.action is Action.ACCEPT:
            each.update(m_each)
        v = held.check(m_held)
        verdicts["held"].append(v.action)
        if v.action is Action.ACCEPT and not held.defer(m_held):
            held.update(m_held)  # the first fix starts the track
        if k % 16 == 15:
            held.flush()
    held.flush()
    assert verdicts["each"] == verdicts["held"]
    assert verdicts["each"].count(Action.REJECT) == 2
    assert each.latest is not None and held.latest is not None
    _close(held.latest, each.latest)


def test_a_held_fix_must_be_flushed_before_an_update_and_a_late_fix_is_not_held() -> None:
    track = Track(SmootherConfig())
    first = _stamped(track, 1.0, 0.0, 0.0)
    assert not track.defer(first)  # no track yet
    track.update(first)
    assert track.defer(_stamped(track, 1.1, 0.05, 0.0)) and track.held == 1
    assert not track.defer(_stamped(track, 1.05, 0.02, 0.0))  # earlier than the held fix
    with pytest.raises(ConfigError):
        track.update(_stamped(track, 1.05, 0.02, 0.0))
    assert track.flush() is not None and track.held == 0 and track.flush() is None
    assert track.latest is not None and track.latest.t == 1.1
