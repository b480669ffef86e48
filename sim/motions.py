"""Bounded motion families of moving-target active-mapping benchmarks: a free path folded into a box.

Four families (``trajectory.kind``):

- ``bounce``: a straight line at constant speed, reflected specularly at the walls of the box;
- ``stop_and_go``: the same line, but the object cruises for ``go_s`` seconds, then stands still for
  ``stop_s`` seconds, and so on (raised-cosine ramps of ``ramp_s`` at each start and stop);
- ``forward_backward``: the line travelled forward for ``go_s`` seconds, then backward for ``go_s``
  seconds (a raised-cosine reversal of 2 ``ramp_s`` between them): it comes back to the same point
  every 2 ``go_s`` seconds;
- ``curved_bounce``: a circle of radius ``turn_radius_m`` at constant speed, reflected at the walls.

How: every family is a *free* path ``p(s)`` in the plane (a line or a circle) travelled with a
distance profile ``s(t)``, then folded into the box ``|x|, |y| <= box_half_m`` (the object's origin
reflects at each wall: the folded path is the mirror image of the free one beyond the wall, so a
curved path's turning sense flips at every reflection). The walls are virtual (nothing in the
pybullet scene). Everything is closed form: ``state(t)`` is exact at any time, no grid, no range.
Speed: ``speed_mps`` while cruising (0.5 m/s: 0.5 m per 1 s step, as every family); the profile's
factor ``f(t)`` in [-1, 1] scales it (``claimed_speed_mps``). The position is continuous everywhere;
the velocity is continuous except at a reflection, where one component changes sign.

Seeded (the episode's trajectory stream): the point at t = 0 (uniform in the inner half of the box),
the heading (uniform, at least 15° away from the box axes, so a bounce is never a back-and-forth on
one line), where in its go/stop cycle the object is at t = 0 (uniform over one cycle) and the
turning sense of ``curved_bounce``.

Heading (object frame x axis), ``heading``:

- ``"velocity"`` (default; the convention of every other family and of the estimator's nominal
  heading): the direction of the velocity; below ``MIN_SPEED_MPS`` (the estimator's 0.05 m/s) the
  heading of the last moment the object was faster is kept. A stop keeps the heading it stopped
  with. A reversal (``forward_backward``) turns the true heading by 180° in one instant: the
  moment the backward speed exceeds 0.05 m/s (the object turns round on the spot, 0.03 s after the
  instant of zero speed with the default ramps; before that it keeps its forward heading).
- ``"path"``: the direction of the path's forward tangent whatever the sign of the speed: an object
  that backs up without turning (its velocity then points along −x of its own frame). Only
  ``forward_backward`` differs between the two modes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from estimator.belief import DEFAULT_MIN_SPEED_MPS

MOTION_KINDS: tuple[str, ...] = ("bounce", "stop_and_go", "forward_backward", "curved_bounce")
#: speed below which the velocity's direction is not a heading (m/s): the estimator's own threshold
MIN_SPEED_MPS = DEFAULT_MIN_SPEED_MPS
#: the seeded heading keeps at least this far from the box axes (rad)
_AXIS_CLEARANCE_RAD = math.radians(15.0)


@dataclass(frozen=True)
class Segment:
    """A piece of a periodic speed profile: the factor goes from ``f0`` to ``f1`` over ``duration_s``
    along a raised cosine (constant when ``f0 == f1``)."""

    duration_s: float
    f0: float
    f1: float

    def factor(self, x_s: float) -> float:
        return self.f0 + (self.f1 - self.f0) * 0.5 * (1.0 - math.cos(math.pi * x_s / self.duration_s))

    def integral(self, x_s: float) -> float:
        """∫_0^x factor (s): distance per unit speed."""
        d = self.duration_s
        return self.f0 * x_s + (self.f1 - self.f0) * 0.5 * (x_s - d / math.pi * math.sin(math.pi * x_s / d))

    def last_at_least(self, x_s: float, level: float) -> float | None:
        """The latest x' in [0, x_s] with |factor(x')| >= level (the factor is monotone here), or None."""
        if abs(self.factor(x_s)) >= level:
            return x_s
        if self.f0 == self.f1:
            return None
        # Before x_s the factor was beyond ±level only on the side it came from: above +level for a
        # falling piece, below -level for a rising one (if it started there at all).
        falling = self.f0 > self.f1
        target = level if falling else -level
        if (self.f0 < target) if falling else (self.f0 > target):
            return None
        c = 1.0 - 2.0 * (target - self.f0) / (self.f1 - self.f0)
        x = self.duration_s / math.pi * math.acos(max(-1.0, min(1.0, c)))
        return min(x, x_s)


class SpeedProfile:
    """A periodic factor ``f(τ)`` (pieces of ``Segment``) and its integral: ``s(t) = v ∫ f``.

    ``phase_s`` is where in the cycle the object is at t = 0; ``s(0) = 0``."""

    def __init__(self, segments: Sequence[Segment], phase_s: float = 0.0) -> None:
        self.segments = tuple(segments)
        self.period_s = float(sum(g.duration_s for g in self.segments))
        ends = np.cumsum([g.duration_s for g in self.segments])
        self._starts = np.concatenate([[0.0], ends[:-1]])
        self._cum = np.concatenate([[0.0], np.cumsum([g.integral(g.duration_s) for g in self.segments])])
        self.per_period = float(self._cum[-1])  # distance per cycle per unit speed (s)
        self.phase_s = float(phase_s) % self.period_s
        self._s0 = 0.0
        self._s0 = self.integral(0.0)

    def _locate(self, t_s: float) -> tuple[int, int, float]:
        """(cycle n, segment i, offset x in the segment) of time ``t_s``."""
        tau = float(t_s) + self.phase_s
        n = math.floor(tau / self.period_s)
        r = tau - n * self.period_s
        i = int(np.clip(np.searchsorted(self._starts, r, side="right") - 1, 0, len(self.segments) - 1))
        return n, i, min(r - float(self._starts[i]), self.segments[i].duration_s)

    def factor(self, t_s: float) -> float:
        _, i, x = self._locate(t_s)
        return self.segments[i].factor(x)

    def integral(self, t_s: float) -> float:
        """∫_0^t f (s), zero at t = 0."""
        n, i, x = self._locate(t_s)
        return n * self.per_period + float(self._cum[i]) + self.segments[i].integral(x) - self._s0

    def last_at_least(self, t_s: float, level: float) -> float:
        """The latest time <= ``t_s`` with |f| >= ``level`` (level <= the profile's peak)."""
        n, i, x = self._locate(t_s)
        base = n * self.period_s - self.phase_s + float(self._starts[i])
        for _ in range(len(self.segments) + 1):
            found = self.segments[i].last_at_least(x, level)
            if found is not None:
                return base + found
            i -= 1
            if i < 0:
                i = len(self.segments) - 1
            x = self.segments[i].duration_s
            base -= x
        raise ValueError(f"the speed profile never reaches {level}")


def constant_profile() -> SpeedProfile:
    return SpeedProfile([Segment(1.0, 1.0, 1.0)])


def stop_and_go_profile(go_s: float, stop_s: float, ramp_s: float, phase_s: float) -> SpeedProfile:
    """Cruise (1) for ``go_s`` including a ramp up and a ramp down of ``ramp_s`` each, then 0 for
    ``stop_s``; distance per cycle ``go_s - ramp_s`` per unit speed."""
    return SpeedProfile(
        [
            Segment(ramp_s, 0.0, 1.0),
            Segment(go_s - 2.0 * ramp_s, 1.0, 1.0),
            Segment(ramp_s, 1.0, 0.0),
            Segment(stop_s, 0.0, 0.0),
        ],
        phase_s,
    )


def forward_backward_profile(go_s: float, ramp_s: float, phase_s: float) -> SpeedProfile:
    """+1 then -1, ``go_s`` each counted between the middles of the reversals (one raised cosine of
    2 ``ramp_s`` from +1 to -1 and back): zero net distance per cycle of 2 ``go_s``."""
    return SpeedProfile(
        [
            Segment(go_s - 2.0 * ramp_s, 1.0, 1.0),
            Segment(2.0 * ramp_s, 1.0, -1.0),
            Segment(go_s - 2.0 * ramp_s, -1.0, -1.0),
            Segment(2.0 * ramp_s, -1.0, 1.0),
        ],
        phase_s,
    )


def fold(u: float, half_m: float) -> tuple[float, float]:
    """(coordinate inside [-half, half], d folded / d u = ±1) of a free coordinate ``u`` (m)."""
    w = (u + half_m) % (4.0 * half_m)
    if w <= 2.0 * half_m:
        return w - half_m, 1.0
    return 3.0 * half_m - w, -1.0


class FoldedMotion:
    """A free line or circle, travelled with a ``SpeedProfile``, folded into a box (module docstring).

    ``p0`` (2,) m: the point at t = 0 (inside the box); ``heading0_rad``: the tangent there;
    ``turn_radius_m`` None for a line, else a circle turning ``turn_sign`` (+1 left, -1 right)."""

    def __init__(
        self,
        kind: str,
        speed_mps: float,
        profile: SpeedProfile,
        box_half_m: float,
        p0: np.ndarray,
        heading0_rad: float,
        turn_radius_m: float | None = None,
        turn_sign: float = 1.0,
        heading: str = "velocity",
    ) -> None:
        self.kind = kind
        self.speed_mps = float(speed_mps)
        self.profile = profile
        self.box_half_m = float(box_half_m)
        self._p0 = np.asarray(p0, dtype=float).reshape(2)
        self._theta0 = float(heading0_rad)
        self._radius = turn_radius_m
        self._sign = float(turn_sign)
        self._heading = heading

    def claimed_speed_mps(self, t_s: float) -> float:
        """What the family promises: ``speed_mps × |f(t)|`` (m/s)."""
        return self.speed_mps * abs(self.profile.factor(t_s))

    def _free(self, s_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Free path point (2,) and unit tangent (2,) at arc length ``s_m``."""
        if self._radius is None:
            tangent = np.array([math.cos(self._theta0), math.sin(self._theta0)])
            return self._p0 + s_m * tangent, tangent
        theta = self._theta0 + self._sign * s_m / self._radius
        k = self._radius * self._sign
        p = self._p0 + k * np.array(
            [math.sin(theta) - math.sin(self._theta0), math.cos(self._theta0) - math.cos(theta)]
        )
        return p, np.array([math.cos(theta), math.sin(theta)])

    def _folded(self, t_s: float) -> tuple[np.ndarray, np.ndarray, float]:
        """Folded position (2,), folded forward tangent (2,) and the signed speed (m/s) at ``t_s``."""
        p, tangent = self._free(self.speed_mps * self.profile.integral(t_s))
        (x, sx), (y, sy) = fold(float(p[0]), self.box_half_m), fold(float(p[1]), self.box_half_m)
        return np.array([x, y]), tangent * np.array([sx, sy]), self.speed_mps * self.profile.factor(t_s)

    def state(self, t_s: float) -> np.ndarray:
        """(x_m, y_m, vx_mps, vy_mps, yaw_rad) at ``t_s``, shape (5,)."""
        p, tangent, speed = self._folded(t_s)
        v = speed * tangent
        if self._heading == "path":
            yaw = math.atan2(tangent[1], tangent[0])
        elif abs(speed) >= MIN_SPEED_MPS:
            yaw = math.atan2(v[1], v[0])
        else:  # the heading of the last moment the object was fast enough to have one
            t_fast = self.profile.last_at_least(t_s, MIN_SPEED_MPS / self.speed_mps)
            _, tangent_h, speed_h = self._folded(t_fast)
            yaw = math.atan2(speed_h * tangent_h[1], speed_h * tangent_h[0])
        return np.array([p[0], p[1], v[0], v[1], yaw])


def make_motion(
    kind: str,
    rng: np.random.Generator,
    speed_mps: float,
    box_half_m: float,
    turn_radius_m: float,
    go_s: float,
    stop_s: float,
    ramp_s: float,
    heading: str = "velocity",
) -> FoldedMotion:
    """One seeded motion of ``kind`` (``MOTION_KINDS``); always the same five uniform draws, in this
    order: start point x and y, heading, cycle phase, turning sense (each family uses what it needs)."""
    if kind not in MOTION_KINDS:
        raise ValueError(f"unknown motion kind {kind!r} (known: {', '.join(MOTION_KINDS)})")
    x_u, y_u, angle_u, phase_u, turn_u = rng.uniform(size=5)
    p0 = 0.5 * box_half_m * (2.0 * np.array([x_u, y_u]) - 1.0)
    width = 0.5 * math.pi - 2.0 * _AXIS_CLEARANCE_RAD
    quadrant = math.floor(4.0 * angle_u)
    heading0 = quadrant * 0.5 * math.pi + _AXIS_CLEARANCE_RAD + width * (4.0 * angle_u - quadrant)
    if kind == "stop_and_go":
        profile = stop_and_go_profile(go_s, stop_s, ramp_s, phase_u * (go_s + stop_s))
    elif kind == "forward_backward":
        profile = forward_backward_profile(go_s, ramp_s, phase_u * 2.0 * go_s)
    else:
        profile = constant_profile()
    radius = turn_radius_m if kind == "curved_bounce" else None
    sign = 1.0 if turn_u < 0.5 else -1.0
    return FoldedMotion(kind, speed_mps, profile, box_half_m, p0, heading0, radius, sign, heading)
