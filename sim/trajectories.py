"""Object trajectories on the ground plane: state (x, y, vx, vy, yaw) at any time t (s).

The object moves at a constant nominal speed ``speed_mps`` (0.5 m/s: 0.5 m per 1 s planning step)
with its yaw tangent to the path. Geometric paths (``line``, ``circle``, ``figure8``, ``wiggle``,
``s_curve``) are parametrised by arc length, so the distance travelled per step is exactly ``speed_mps * dt``;
they pass through the origin at t = 0 (or, with ``random_phase``, through a seeded point of one period)
and extend naturally to negative times (bootstrap measurements).
``cv_random`` is a seeded sample of the white-noise-on-acceleration prior with spectral density ``q_c``
(the motion model the estimator assumes), with a weak pull back to the nominal speed and into a disc
arena so that long episodes stay plausible.
``bounce``, ``stop_and_go``, ``forward_backward`` and ``curved_bounce`` move inside the box
``|x|, |y| <= box_half_m``, seeded like ``cv_random`` (``sim.motions``); ``csv`` replays a recorded
track, ``csv_path`` (``sim.track_csv``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, Protocol, get_args

import numpy as np

from estimator.motion import process_noise
from sim.errors import SimConfigError
from sim.motions import MIN_SPEED_MPS, MOTION_KINDS, make_motion
from sim.track_csv import load_track

TrajectoryKind = Literal[
    "cv_random",
    "circle",
    "figure8",
    "line",
    "wiggle",
    "s_curve",
    "bounce",
    "stop_and_go",
    "forward_backward",
    "curved_bounce",
    "csv",
]
TRAJECTORY_KINDS: tuple[str, ...] = get_args(TrajectoryKind)
HEADINGS = ("velocity", "path")


@dataclass(frozen=True)
class TrajectoryConfig:
    """Which path and its shape. Lengths in m, times in s; ``q_c`` only drives ``cv_random``."""

    kind: TrajectoryKind = "cv_random"
    speed_mps: float = 0.5
    q_c: float = 0.01
    radius_m: float = 2.5
    amplitude_m: float = 0.6
    wavelength_m: float = 4.5
    arena_radius_m: float = 6.0
    speed_gain: float = 0.5
    cv_dt_s: float = 0.05
    #: geometric paths: start each episode at a point of the path drawn uniformly over one period from
    #: the episode seed (False: every episode passes through the origin at t = 0)
    random_phase: bool = False
    #: bounce, stop_and_go, forward_backward, curved_bounce: the box |x|, |y| <= box_half_m (m)
    box_half_m: float = 2.0
    #: curved_bounce: radius of the free circle (m)
    turn_radius_m: float = 3.0
    #: stop_and_go: seconds moving between stops; forward_backward: seconds per leg
    go_s: float = 4.0
    #: stop_and_go: seconds standing still
    stop_s: float = 2.0
    #: stop_and_go, forward_backward: raised-cosine ramp at each start and stop (a reversal takes 2x)
    ramp_s: float = 0.5
    #: the box families' yaw: "velocity" (x along the velocity, held when slow) or "path" (x along
    #: the path's forward tangent: a reversing object backs up instead of turning round)
    heading: str = "velocity"
    #: kind = "csv": the track file, rows t,x,y[,yaw] (sim.track_csv)
    csv_path: str = ""

    def __post_init__(self) -> None:
        if self.kind not in TRAJECTORY_KINDS:
            raise SimConfigError(
                f"trajectory.kind: expected one of {list(TRAJECTORY_KINDS)}, got {self.kind!r}"
            )
        for name in (
            "speed_mps",
            "radius_m",
            "amplitude_m",
            "wavelength_m",
            "arena_radius_m",
            "cv_dt_s",
            "box_half_m",
            "turn_radius_m",
            "go_s",
            "stop_s",
            "ramp_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise SimConfigError(f"trajectory.{name}: must be a positive number, got {value!r}")
        if not (math.isfinite(self.q_c) and self.q_c >= 0.0) or not (self.speed_gain >= 0.0):
            raise SimConfigError("trajectory.q_c and trajectory.speed_gain must be >= 0")
        self._check_motion_keys()

    def _check_motion_keys(self) -> None:
        if self.heading not in HEADINGS:
            raise SimConfigError(
                f"trajectory.heading: expected one of {list(HEADINGS)}, got {self.heading!r}"
            )
        if not self.go_s > 2.0 * self.ramp_s:
            raise SimConfigError(
                f"trajectory.go_s: must exceed 2 x ramp_s = {2.0 * self.ramp_s!r}, got {self.go_s!r}"
            )
        if self.kind in MOTION_KINDS and not self.speed_mps > MIN_SPEED_MPS:
            raise SimConfigError(
                f"trajectory.speed_mps: {self.kind} needs more than {MIN_SPEED_MPS} m/s, "
                f"got {self.speed_mps!r}"
            )
        if (self.kind == "csv") != bool(self.csv_path):
            raise SimConfigError(
                "trajectory.csv_path: set it exactly when kind = 'csv' "
                f"(kind {self.kind!r}, csv_path {self.csv_path!r})"
            )


class Trajectory(Protocol):
    """A planar object motion."""

    kind: str

    def state(self, t_s: float) -> np.ndarray:
        """(x_m, y_m, vx_mps, vy_mps, yaw_rad) at ``t_s``, shape (5,)."""
        ...


class ArcLengthPath:
    """A smooth parametric curve ``c(u)`` travelled at constant speed (numeric arc-length inversion)."""

    def __init__(
        self,
        kind: str,
        curve: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
        speed_mps: float,
        t_range_s: tuple[float, float],
        du: float = 1e-3,
        u0: float = 0.0,
    ) -> None:
        self.kind = kind
        self.speed_mps = speed_mps
        self._curve = curve
        s_lo, s_hi = speed_mps * t_range_s[0], speed_mps * t_range_s[1]
        # Grow the parameter table until it covers the arc-length range needed (|c'| is bounded below).
        span = max(abs(s_lo), abs(s_hi), 1.0) + abs(u0)
        while True:
            u = np.arange(-span, span + du, du)
            _, d = curve(u)
            ds = np.hypot(d[:, 0], d[:, 1])
            s = np.concatenate([[0.0], np.cumsum(0.5 * (ds[1:] + ds[:-1]) * du)])
            s -= np.interp(u0, u, s)  # arc length 0 (t = 0) at parameter u0
            if s[0] <= s_lo and s[-1] >= s_hi:
                break
            span *= 2.0
        self._u, self._s = u, s

    def state(self, t_s: float) -> np.ndarray:
        u = np.interp(self.speed_mps * float(t_s), self._s, self._u)
        p, d = self._curve(np.array([u]))
        tangent = d[0] / np.hypot(d[0, 0], d[0, 1])
        v = self.speed_mps * tangent
        return np.array([p[0, 0], p[0, 1], v[0], v[1], math.atan2(tangent[1], tangent[0])])


def _line(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.stack([u, np.zeros_like(u)], 1), np.stack([np.ones_like(u), np.zeros_like(u)], 1)


def _circle(r: float) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    def c(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = u / r
        return (np.stack([r * np.sin(a), r * (1.0 - np.cos(a))], 1), np.stack([np.cos(a), np.sin(a)], 1))

    return c


def _figure8(a: float) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    # Lemniscate of Gerono, parameter scaled so u is roughly arc length: c'(u) never vanishes.
    def c(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = u / a
        return (
            np.stack([a * np.sin(w), 0.5 * a * np.sin(2 * w)], 1),
            np.stack([np.cos(w), np.cos(2 * w)], 1),
        )

    return c


def _sine(amplitude: float, wavelength: float) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    k = 2.0 * math.pi / wavelength

    def c(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (
            np.stack([u, amplitude * np.sin(k * u)], 1),
            np.stack([np.ones_like(u), amplitude * k * np.cos(k * u)], 1),
        )

    return c


class CvRandomPath:
    """A seeded WNOA sample path (exact discretisation on a fine grid), Hermite-interpolated in time."""

    kind = "cv_random"

    def __init__(
        self, cfg: TrajectoryConfig, rng: np.random.Generator, t_range_s: tuple[float, float]
    ) -> None:
        h = cfg.cv_dt_s
        n = math.ceil((t_range_s[1] - t_range_s[0]) / h) + 2
        self._t0, self._h = float(t_range_s[0]), h
        heading = float(rng.uniform(-math.pi, math.pi))
        v0 = cfg.speed_mps
        # Start where a straight path would put the object so that t = 0 is near the arena centre.
        x = np.array([v0 * math.cos(heading), v0 * math.sin(heading)] * 2) * np.array(
            [self._t0, self._t0, 1, 1]
        )
        w, vecs = np.linalg.eigh(process_noise(h, cfg.q_c))
        root = vecs * np.sqrt(np.clip(w, 0.0, None))
        states = np.empty((n, 4))
        states[0] = x
        for i in range(1, n):
            p, v = x[:2], x[2:]
            speed = float(np.hypot(*v))
            # Deterministic drift (why: a pure random walk in velocity drifts far from the nominal
            # ≈0.5 m/step and out of any arena within a few episodes' lengths).
            acc = np.zeros(2)
            if speed > 1e-9:
                acc -= cfg.speed_gain * (speed - v0) * v / speed
            r = float(np.hypot(*p))
            if r > cfg.arena_radius_m:
                acc -= cfg.speed_gain * (r - cfg.arena_radius_m) * p / r
            x = np.concatenate([p + v * h + 0.5 * acc * h * h, v + acc * h]) + root @ rng.standard_normal(4)
            states[i] = x
        # Shift so that the state at t = 0 sits at the origin (like the geometric paths).
        i0 = -self._t0 / h
        lo = math.floor(i0)
        frac = i0 - lo
        states[:, :2] -= (1 - frac) * states[lo, :2] + frac * states[min(lo + 1, n - 1), :2]
        self._states = states
        self._prev_yaw = heading

    def state(self, t_s: float) -> np.ndarray:
        f = (float(t_s) - self._t0) / self._h
        i = int(np.clip(math.floor(f), 0, len(self._states) - 2))
        s = float(np.clip(f - i, 0.0, 1.0))
        a, b = self._states[i], self._states[i + 1]
        h = self._h
        # Cubic Hermite in position with the velocities as tangents; velocity linear (WNOA-consistent).
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        p = h00 * a[:2] + h10 * h * a[2:] + h01 * b[:2] + h11 * h * b[2:]
        v = (1 - s) * a[2:] + s * b[2:]
        yaw = math.atan2(v[1], v[0]) if np.hypot(*v) > 1e-6 else self._prev_yaw
        return np.array([p[0], p[1], v[0], v[1], yaw])


def episode_time_range(bootstrap_measurements: int, iterations: int, dt_s: float) -> tuple[float, float]:
    """The times (s) an episode may ask a trajectory for: its bootstrap fixes before t = 0 and its
    iterations after, with two steps of margin on each side (a measurement delay, faster fixes)."""
    return (-(bootstrap_measurements + 2) * dt_s, (iterations + 2) * dt_s)


def make_trajectory(
    cfg: TrajectoryConfig,
    rng: np.random.Generator | None = None,
    t_range_s: tuple[float, float] = (-10.0, 60.0),
    phase: float = 0.0,
) -> Trajectory:
    """Build the configured trajectory, valid for times in ``t_range_s`` (cv_random and the box
    families need ``rng``; a csv track must last the range).

    ``phase`` in [0, 1): where on one period of a geometric path the object is at t = 0 (0: the
    origin); ignored by ``line`` (no period), ``cv_random`` and the box families (random by
    construction) and ``csv``."""
    if not t_range_s[0] < 0.0 < t_range_s[1]:
        raise SimConfigError(f"trajectory time range must contain 0, got {t_range_s}")
    v = cfg.speed_mps
    if cfg.kind == "cv_random":
        if rng is None:
            raise SimConfigError("trajectory.kind = cv_random needs an explicit np.random.Generator")
        return CvRandomPath(cfg, rng, t_range_s)
    if cfg.kind in MOTION_KINDS:
        if rng is None:
            raise SimConfigError(f"trajectory.kind = {cfg.kind} needs an explicit np.random.Generator")
        return make_motion(
            cfg.kind, rng, v, cfg.box_half_m, cfg.turn_radius_m, cfg.go_s, cfg.stop_s, cfg.ramp_s, cfg.heading
        )
    if cfg.kind == "csv":
        return load_track(cfg.csv_path, t_range_s)
    curves = {
        "line": _line,
        "circle": _circle(cfg.radius_m),
        "figure8": _figure8(cfg.radius_m),
        "wiggle": _sine(0.5 * cfg.amplitude_m, cfg.wavelength_m / 3.0),
        "s_curve": _sine(cfg.amplitude_m, cfg.wavelength_m),
    }
    periods = {
        "line": 0.0,
        "circle": 2.0 * math.pi * cfg.radius_m,
        "figure8": 2.0 * math.pi * cfg.radius_m,
        "wiggle": cfg.wavelength_m / 3.0,
        "s_curve": cfg.wavelength_m,
    }
    if not 0.0 <= phase < 1.0:
        raise SimConfigError(f"trajectory phase must be in [0, 1), got {phase!r}")
    return ArcLengthPath(cfg.kind, curves[cfg.kind], v, t_range_s, u0=phase * periods[cfg.kind])
