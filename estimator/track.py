"""One target's track: the checks a position fix passes before it may touch the smoother, and the update.

``Track.check`` decides, in this order, without touching the smoother:

1. ``duplicate``: a ``seq`` its source already delivered (``estimator.sequence``; a late one filling a
   gap passes, and so does a fix without a seq);
2. ``sigma_floor``: a sigma or covariance below ``min_sigma_m`` claims a precision no sensor has (and
   drives the solve singular);
3. the first fix of a track is accepted (it starts the track);
4. ``time_jump``: more than ``max_time_jump_s`` from the track's latest fix, either way;
5. ``numeric``: the dry-run Kalman update of the fix against the belief propagated to its time
   (``motion.propagate_either_way``) would not be finite, or would leave ``max_abs_coord_m``;
6. ``outlier``: the squared Mahalanobis distance of the fix is above the ``gate_p`` quantile of
   chi-square on 2 dof;
7. the restart rule: ``restart_after`` refused fixes in a row (jumps, or outliers) that agree with each
   other (each inside the gate of a fresh track started from the ones before it) restart the track from
   them (a source whose clock really jumped, a target re-acquired elsewhere), so no target stays frozen;
   a fix that passes ends the streak.

Then ``Track.update`` applies an accepted fix and ``Track.restart`` swaps in the track started from the
streak; ``too_old`` and the smoother's other refusals leave it unchanged by its own contract. A refused
fix changes neither the smoother nor the accepted fixes: only the seq bookkeeping (so that a resent
duplicate stays one) and the refused-fix streaks of the restart rule remember it. ``Track.offer`` does
all of it in one call (the in-process runner); the service calls the steps itself so that it can encode
its outputs before it commits.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from estimator.belief import Belief
from estimator.errors import ConfigError, EstimatorError
from estimator.gate import carried
from estimator.measurements import Fix, validate_cov, validate_fix
from estimator.motion import propagate, propagate_either_way
from estimator.sequence import SeqTracker, SeqVerdict
from estimator.smoother import Smoother, SmootherConfig, make_smoother

__all__ = [
    "Action",
    "Outcome",
    "Stamped",
    "Track",
    "TrackPolicy",
    "Verdict",
    "chi2_threshold",
    "consistent",
    "innovation",
    "reason_of",
]


def chi2_threshold(p: float, dof: int = 2) -> float:
    """The ``p`` quantile of chi-square with 2 degrees of freedom (closed form: -2 ln(1 - p))."""
    if dof != 2:
        raise ConfigError("only the 2-dof gate of planar fixes is needed here")
    if isinstance(p, bool) or not isinstance(p, int | float) or not 0.0 < p < 1.0:
        raise ConfigError(f"gate probability must be in (0, 1), got {p!r}")
    return -2.0 * math.log1p(-p)


def reason_of(exc: EstimatorError) -> str:
    """Counter slug of an estimator refusal (``too_old``, ``invalid_measurement``, ...)."""
    return str(getattr(type(exc), "reason", "estimator_error"))


@dataclass(frozen=True)
class TrackPolicy:
    """The thresholds of the checks (``gate_p`` None: no outlier gate)."""

    max_time_jump_s: float = 60.0
    gate_p: float | None = 0.9999
    restart_after: int = 3
    min_sigma_m: float = 1e-4
    max_abs_coord_m: float = math.inf  # a posterior farther out is refused ``numeric``
    recent: int = 64  # accepted fixes kept to rebuild the track after a failed commit

    def __post_init__(self) -> None:
        for name in ("max_time_jump_s", "min_sigma_m", "max_abs_coord_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not v > 0 or math.isnan(v):
                raise ConfigError(f"{name} must be > 0, got {v!r}")
        for name in ("restart_after", "recent"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"{name} must be an integer >= 1, got {v!r}")
        if self.gate_p is not None:
            chi2_threshold(self.gate_p)

    @property
    def threshold(self) -> float | None:
        """The gate on d^2, or None when the gate is off."""
        return None if self.gate_p is None else chi2_threshold(self.gate_p)


@dataclass(frozen=True, eq=False)
class Stamped:
    """A fix at ``t_s``; ``R`` (2, 2) is the covariance the smoother uses for it (computed once)."""

    t_s: float
    fix: Fix
    R: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        f = self.fix
        R = np.asarray(f.cov, dtype=float) if f.cov is not None else np.eye(2) * f.sigma_m * f.sigma_m
        object.__setattr__(self, "R", R)


class Action(Enum):
    ACCEPT = "accept"
    RESTART = "restart"  # with the streak of fixes to start from
    REJECT = "reject"  # with a reason and a one-line message


@dataclass(frozen=True)
class Verdict:
    action: Action
    reason: str = ""
    message: str = ""
    fixes: tuple[Stamped, ...] = ()
    seq: SeqVerdict = SeqVerdict.NEW  # what the seq bookkeeping said (late fills, source restarts)


@dataclass(frozen=True)
class Innovation:
    d2: float  # squared Mahalanobis distance of the fix from the propagated belief
    posterior_ok: bool  # the Kalman update of this fix is finite and inside the coordinate range


def innovation(belief: Belief, m: Stamped, q_c: float, max_abs_coord_m: float = math.inf) -> Innovation:
    """The fix ``m`` against ``belief`` propagated to its time: d^2 and the dry run of the update."""
    mean, P = propagate_either_way(belief.mean[:4], belief.cov[:4, :4], m.t_s - belief.t, q_c)
    S = P[:2, :2] + m.R
    det = float(S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0])
    if not (math.isfinite(det) and det > 0.0):
        return Innovation(d2=math.inf, posterior_ok=False)
    S_inv = np.array([[S[1, 1], -S[0, 1]], [-S[1, 0], S[0, 0]]]) / det
    nu = np.asarray(m.fix.xy, dtype=float) - mean[:2]
    w = S_inv @ nu
    d2 = float(nu @ w)
    PHt = P[:, :2]
    post = mean + PHt @ w
    diag = np.diag(P) - np.sum((PHt @ S_inv) * PHt, axis=1)  # diag of P - P H^T S^-1 H P
    ok = bool(
        np.all(np.isfinite(post))
        and np.all(np.isfinite(diag))
        and max(abs(post[0]), abs(post[1])) <= max_abs_coord_m
        and diag.min() >= -1e-9 * max(1.0, float(np.diag(P).max()))
    )
    return Innovation(d2=d2 if math.isfinite(d2) else math.inf, posterior_ok=ok)


def consistent(fixes: Sequence[Stamped], config: SmootherConfig, threshold: float, max_gap_s: float) -> bool:
    """True if the fixes (in arrival order) move forward in time by at most ``max_gap_s`` each and every
    one lies inside the gate of a Kalman track started from the fixes before it (prior as the
    smoother's: ``init_pos_var``, ``init_vel_var``)."""
    if not fixes:
        return False
    first = fixes[0]
    mean = np.array([first.fix.xy[0], first.fix.xy[1], 0.0, 0.0])
    pv, vv = float(config.init_pos_var), float(config.init_vel_var)
    P = np.diag([pv, pv, vv, vv])
    t = first.t_s
    for k, f in enumerate(fixes):
        if k > 0 and not (t <= f.t_s <= t + max_gap_s):
            return False
        mp, Pp = propagate(mean, P, f.t_s - t, float(config.q_c))
        S = Pp[:2, :2] + f.R
        nu = np.asarray(f.fix.xy, dtype=float) - mp[:2]
        try:
            S_inv = np.linalg.inv(S)
        except np.linalg.LinAlgError:
            return False
        if k > 0 and not float(nu @ S_inv @ nu) <= threshold:
            return False
        K = Pp[:, :2] @ S_inv
        mean, P, t = mp + K @ nu, Pp - K @ S @ K.T, f.t_s
    return True


def floor_message(R: np.ndarray, min_sigma_m: float) -> str | None:
    """Why ``R`` (2, 2) is below the noise floor, or None when its smallest sigma is at least the floor."""
    a, b, c = float(R[0, 0]), 0.5 * float(R[0, 1] + R[1, 0]), float(R[1, 1])
    smallest = 0.5 * (a + c) - math.hypot(0.5 * (a - c), b)  # the smaller eigenvalue, closed form
    if smallest >= min_sigma_m * min_sigma_m:
        return None
    shown = math.sqrt(smallest) if smallest > 0 else smallest
    return f"measurement sigma {shown:.3g} m is below the floor of {min_sigma_m:g} m"


@dataclass(frozen=True)
class Outcome:
    """What ``Track.offer`` did: the verdict, and the belief after the fix when it was applied."""

    verdict: Verdict
    belief: Belief | None = None

    @property
    def accepted(self) -> bool:
        return self.belief is not None


@dataclass
class Track:
    """One target's smoother and what its checks remember (single-threaded)."""

    config: SmootherConfig
    policy: TrackPolicy = field(default_factory=TrackPolicy)
    smoother: Smoother | None = None  # None until the first accepted fix
    seqs: SeqTracker = field(default_factory=SeqTracker)
    jumped: list[Stamped] = field(default_factory=list)
    gated: list[Stamped] = field(default_factory=list)
    recent: deque[Stamped] = field(init=False)

    def __post_init__(self) -> None:
        self.recent = deque(maxlen=self.policy.recent)
        self._threshold = self.policy.threshold
        self._held: list[tuple[Stamped, float]] = []  # accepted, not in the smoother yet, heading before
        self._carried: Belief | None = None  # the belief after the held fixes (``estimator.gate``)

    def stamped(self, t_s: object, xy: object, sigma_m: object = None, cov: object = None) -> Stamped:
        """A validated fix as the smoother will take it (``sigma_m`` None: the configured ``meas_sigma``);
        raises ``InvalidMeasurementError`` with one line."""
        t, z, s = validate_fix(t_s, xy, sigma_m)
        R = None if cov is None else validate_cov(cov)
        return Stamped(t, Fix(xy=z, sigma_m=float(self.config.meas_sigma) if s is None else s, cov=R))

    def check_seq(self, source: str | None, seq: int | None, *, anonymous: bool = False) -> SeqVerdict:
        """Record ``seq`` of ``source`` (the fix's key when it has no id: ``anonymous``)."""
        if seq is None or source is None:
            return SeqVerdict.NEW
        return self.seqs.observe(source, seq, anonymous=anonymous)

    def check(
        self, m: Stamped, source: str | None = None, seq: int | None = None, *, anonymous: bool = False
    ) -> Verdict:
        """What to do with ``m`` (the module docstring's order); changes no smoother."""
        sv = self.check_seq(source, seq, anonymous=anonymous)
        if sv is SeqVerdict.DUPLICATE:
            return Verdict(Action.REJECT, "duplicate", f"seq {seq} of this source was seen already", seq=sv)
        floor = floor_message(m.R, self.policy.min_sigma_m)
        if floor is not None:
            return Verdict(Action.REJECT, "sigma_floor", floor, seq=sv)
        latest = self._carried if self._carried is not None else self.latest
        if latest is None:
            return Verdict(Action.ACCEPT, seq=sv)
        if abs(m.t_s - latest.t) > self.policy.max_time_jump_s:
            return self._jumped(m, latest, sv)
        self.jumped.clear()
        inn = innovation(latest, m, float(self.config.q_c), self.policy.max_abs_coord_m)
        if not inn.posterior_ok:
            message = f"the update with the fix at t={m.t_s!r} would not be finite"
            return Verdict(Action.REJECT, "numeric", message, seq=sv)
        if self._threshold is not None and not inn.d2 <= self._threshold:
            return self._outlier(m, inn.d2, sv)
        self.gated.clear()
        return Verdict(Action.ACCEPT, seq=sv)

    def _jumped(self, m: Stamped, latest: Belief, sv: SeqVerdict) -> Verdict:
        self.gated.clear()
        self.jumped = self._streak(self.jumped, m)
        if len(self.jumped) >= self.policy.restart_after:
            fixes, self.jumped = tuple(self.jumped), []
            return Verdict(Action.RESTART, "time_jump", fixes=fixes, seq=sv)
        dt = m.t_s - latest.t
        side = "after" if dt > 0 else "before"
        message = (
            f"t={m.t_s!r} is {abs(dt):.6g} s {side} the track's latest fix (t={latest.t!r}); the limit is "
            f"{self.policy.max_time_jump_s:g} s ({len(self.jumped)} of {self.policy.restart_after} to "
            "restart)"
        )
        return Verdict(Action.REJECT, "time_jump", message, seq=sv)

    def _outlier(self, m: Stamped, d2: float, sv: SeqVerdict) -> Verdict:
        self.gated = self._streak(self.gated, m)
        if len(self.gated) >= self.policy.restart_after:
            fixes, self.gated = tuple(self.gated), []
            return Verdict(Action.RESTART, "outlier", fixes=fixes, seq=sv)
        x, y = (float(v) for v in m.fix.xy)
        message = (
            f"fix ({x:.6g}, {y:.6g}) at t={m.t_s!r} is outside the gate (d2 = {d2:.4g} > "
            f"{self._threshold:.4g}; {len(self.gated)} of {self.policy.restart_after} to restart)"
        )
        return Verdict(Action.REJECT, "outlier", message, seq=sv)

    def _streak(self, streak: list[Stamped], m: Stamped) -> list[Stamped]:
        """``streak + [m]`` if those agree with each other, else ``[m]`` alone."""
        cands = [*streak, m]
        gate = math.inf if self._threshold is None else self._threshold
        return cands if consistent(cands, self.config, gate, self.policy.max_time_jump_s) else [m]

    # ------------------------------------------------------------------ applying
    def fresh(self, fixes: Iterable[Stamped]) -> tuple[Smoother, Belief]:
        """A new smoother fed ``fixes`` in time order, built aside (this track is unchanged)."""
        smoother = make_smoother(self.config)
        current: Belief | None = None
        for f in sorted(fixes, key=lambda f: f.t_s):
            current = smoother.update(f.t_s, f.fix.xy, f.fix.sigma_m, cov=f.fix.cov)
        if current is None:
            raise ConfigError("a track starts from at least one fix")
        return smoother, current

    @property
    def latest(self) -> Belief | None:
        """The smoother's latest belief (None before the first fix); held fixes are not in it."""
        return None if self.smoother is None else self.smoother.latest

    @property
    def held(self) -> int:
        """Number of fixes ``defer`` holds for the next ``flush``."""
        return len(self._held)

    def defer(self, m: Stamped) -> bool:
        """Hold an accepted fix for ``flush`` (one smoother update for several fixes) and check the next
        fix against the belief after it, carried by the Kalman step (``estimator.gate``): True. False
        (nothing held) when that would not equal one update per fix: no track yet, pose tracking, a
        robust loss, or a fix earlier than the track's latest; then ``flush`` and ``update`` it."""
        base = self._carried if self._carried is not None else self.latest
        if base is None or base.pose_tracking or self.config.robust is not None or m.t_s < base.t:
            return False
        self._carried = carried(base, m.t_s, m.fix)
        self._held.append((m, self._carried.prev_heading_rad))
        return True

    def flush(self) -> Belief | None:
        """Apply the held fixes in one ``Smoother.update_many``; the belief after them (None: none held).
        Nothing stays held, whatever the update raises."""
        held, self._held, self._carried = self._held, [], None
        if not held:
            return None
        assert self.smoother is not None  # defer holds fixes only on a started track
        return self.smoother.update_many([(m.t_s, m.fix) for m, _ in held], [h for _, h in held])

    def update(self, m: Stamped) -> Belief:
        """Apply an accepted ``m`` (the first one starts the smoother); ``EstimatorError`` (``too_old``,
        ...) leaves the track unchanged. Call ``commit(m)`` once the result is used (and ``flush`` first
        when fixes are held)."""
        if self._held:
            raise ConfigError("fixes are held: flush them before an update")
        if self.smoother is None:
            smoother, current = self.fresh([m])
            self.smoother = smoother
            return current
        return self.smoother.update(m.t_s, m.fix.xy, m.fix.sigma_m, cov=m.fix.cov)

    def commit(self, m: Stamped) -> None:
        """``m`` counts as accepted (kept to rebuild the track from)."""
        self.recent.append(m)

    def restart(self, smoother: Smoother, fixes: Sequence[Stamped]) -> None:
        """Swap in ``smoother`` (from ``fresh(fixes)``), started from ``fixes``."""
        self._held, self._carried = [], None
        self.smoother = smoother
        self.recent.clear()
        self.recent.extend(fixes)

    def rebuild(self) -> None:
        """Start the smoother again from the last accepted fixes (after a commit failed half-way)."""
        self._held, self._carried = [], None
        self.smoother, _ = self.fresh(self.recent)

    def offer(
        self, m: Stamped, source: str | None = None, seq: int | None = None, *, anonymous: bool = False
    ) -> Outcome:
        """``check`` and, if it passes, apply: the belief after ``m``, or the reason it changed nothing."""
        v = self.check(m, source, seq, anonymous=anonymous)
        try:
            if v.action is Action.RESTART:
                smoother, current = self.fresh(v.fixes)
                self.restart(smoother, v.fixes)
                return Outcome(v, current)
            if v.action is Action.ACCEPT:
                current = self.update(m)
                self.commit(m)
                return Outcome(v, current)
        except EstimatorError as exc:
            return Outcome(Verdict(Action.REJECT, reason_of(exc), str(exc), seq=v.seq))
        return Outcome(v)
