"""Fixed-lag smoother facade, its typed config, the backend registry and ``make_smoother``.

A ``Smoother`` is one small facade composed of a replaceable *core* (the math of one backend):

1. validate the measurement completely (before any state is touched, so a rejected input leaves the
   smoother unchanged and working);
2. hand it to the core (``estimator.timeline``): the first fix initializes, a later time adds a state,
   the same time adds a second measurement of the latest state (two sources); a pose measurement
   (``update_pose``) starts pose tracking the first time (``estimator.pose_model``);
3. a measurement older than the latest but inside the window is inserted at its own time: a fresh core
   restored from the current core's checkpoint (everything older than the window) re-applies the
   window's log in time order, so the result equals in-order arrival; older than the window it is
   refused (``TooOldError``, reason ``too_old``);
4. wrap the core's ``(mean, cov)`` of the latest state into a ``Belief`` that carries the heading
   continuity (``prev_heading_rad`` = heading of the previously returned belief).

Every backend's latest belief equals the Kalman filter over *all* measurements (fixed-lag smoothers
marginalize dropped states into a prior instead of forgetting them), so ``kalman`` is the exact
reference. Adding a backend is one module with a core class plus one line in ``BACKENDS``.

The GTSAM cores import ``gtsam`` only when constructed, so ``import estimator`` stays light enough for
a planner process.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal, Protocol, overload

import numpy as np
from numpy.typing import ArrayLike

from estimator.batch import BatchCore
from estimator.belief import DEFAULT_MIN_SPEED_MPS, Belief
from estimator.consistency import ConsistencyConfig, ConsistencyMonitor, fix_nis, pose_nis
from estimator.errors import ConfigError, NotInitializedError, TimeOrderError, TooOldError
from estimator.gate import heading_chain, new_time_chunks
from estimator.isam2 import Isam2Core
from estimator.kalman import KalmanCore
from estimator.measurements import Fix, Measurement, validate_cov, validate_fix, validate_pose
from estimator.pose_model import PoseParams
from estimator.timeline import Entry, RawPose, apply_entry, trim

RobustLoss = Literal["huber", "cauchy"]


class SmootherCore(Protocol):
    """The math of one backend. Inputs are already validated and resolved by ``Smoother``."""

    @property
    def pose_tracking(self) -> bool:
        """True once a pose measurement has augmented the state to 9 entries."""
        ...

    def apply(self, t_s: float, m: Measurement) -> None:
        """Apply ``m`` at ``t_s`` >= the latest time: the first fix initializes (prior ``[xy, 0, 0]``),
        a later time adds a state linked by the motion prior, the latest time adds a measurement."""
        ...

    def mean(self) -> np.ndarray:
        """Mean of the latest state, (4,) or (9,)."""
        ...

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean and covariance of the latest state."""
        ...

    def checkpoint(self) -> object | None:
        """Everything older than the window, restorable into a fresh core (None: nothing dropped yet)."""
        ...

    def restore(self, ckpt: Any) -> None:
        """Start a fresh core from ``checkpoint()`` of another core with the same settings."""
        ...


class CoreFactory(Protocol):
    """Constructor signature every core class has (plain arguments, no config object)."""

    def __call__(
        self, *, q_c: float, window: int, init_pos_var: float, init_vel_var: float,
        robust: RobustLoss | None, robust_k: float, pose: PoseParams,
    ) -> SmootherCore: ...


#: Backend name -> core class. One line per backend.
BACKENDS: dict[str, CoreFactory] = {
    "isam2": Isam2Core,
    "batch": BatchCore,
    "kalman": KalmanCore,
}


def _is_number(value: object) -> bool:
    return not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)


def _check_number(name: str, value: object, *, allow_zero: bool = False) -> None:
    if not _is_number(value) or value < 0 or (value == 0 and not allow_zero):  # type: ignore[operator]
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"smoother.{name}: must be a finite number {bound}, got {value!r}")


@dataclass(frozen=True)
class SmootherConfig:
    """Estimator settings (defaults follow the paper: window L = 10, sigma 0.10 m).

    ``window`` is the number of states kept (L measurement times); older ones are marginalized into a
    prior, and a measurement older than the oldest kept state is refused as too old. ``robust`` wraps
    every position fix in a Huber or Cauchy loss with parameter ``robust_k`` (in units of sigma); the
    ``kalman`` backend has no robust variant.

    Pose tracking (used only once ``update_pose`` is called; docs/estimator-model.md): ``q_yaw``
    (rad^2/s^3) drives the heading / yaw-rate WNOA process; the anchor random walk has ``q_anchor``
    (m^2/s, x and y) and ``q_anchor_yaw`` (rad^2/s); at the first pose the heading prior is the nominal
    heading with variance ``init_yaw_var`` (rad^2), the yaw rate 0 with ``init_yaw_rate_var``
    ((rad/s)^2), the anchor 0 with ``anchor_sigma_xy_m`` / ``anchor_sigma_yaw_rad``. A pose covariance
    with a position sigma below ``min_pose_sigma_m`` or a yaw sigma below ``min_pose_sigma_rad`` is
    refused. ``lateral_sigma_mps`` (m/s; default 0.1; 0 or None: off) adds one lateral-velocity factor
    per pose-tracking state (the object moves along its heading; ``estimator.pose_model``), which makes
    the anchor's yaw observable; it never applies without pose measurements. ``anchor_turns`` turns
    the anchor's translation with the predicted yaw rate from state to state (the map frame is fixed
    to the object's body; ``estimator.pose_model``) instead of a pure world-frame random walk.
    """

    backend: str = "isam2"
    q_c: float = 0.010
    meas_sigma: float = 0.10
    window: int = 10
    init_pos_var: float = 1.0
    init_vel_var: float = 1.0
    robust: RobustLoss | None = None
    robust_k: float = 1.345
    min_speed_mps: float = DEFAULT_MIN_SPEED_MPS
    q_yaw: float = PoseParams.q_yaw
    q_anchor: float = PoseParams.q_anchor
    q_anchor_yaw: float = PoseParams.q_anchor_yaw
    init_yaw_var: float = PoseParams.init_yaw_var
    init_yaw_rate_var: float = PoseParams.init_yaw_rate_var
    anchor_sigma_xy_m: float = PoseParams.anchor_sigma_xy_m
    anchor_sigma_yaw_rad: float = PoseParams.anchor_sigma_yaw_rad
    min_pose_sigma_m: float = 1e-4
    min_pose_sigma_rad: float = 1e-4
    lateral_sigma_mps: float | None = PoseParams.lateral_sigma_mps
    anchor_turns: bool = PoseParams.anchor_turns
    #: Consistency monitor (``estimator.consistency``): NIS of the in-order fixes and poses over this
    #: many measurements against the two-sided ``consistency_alpha`` chi-square band; 0: off (the
    #: belief's ``consistency`` stays "").
    consistency_window: int = 0
    consistency_alpha: float = 0.01

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            known = ", ".join(BACKENDS)
            raise ConfigError(f"smoother.backend: unknown backend {self.backend!r} (known: {known})")
        _check_number("q_c", self.q_c, allow_zero=True)
        if self.q_c == 0 and self.backend != "kalman":
            # The WNOA factor's noise is Q(dt) itself: q_c = 0 makes it singular (a hard constraint).
            raise ConfigError(f"smoother.q_c: the {self.backend} backend needs q_c > 0, got 0")
        for name in ("meas_sigma", "init_pos_var", "init_vel_var", "robust_k"):
            _check_number(name, getattr(self, name))
        if isinstance(self.window, bool) or not isinstance(self.window, int) or self.window < 2:
            raise ConfigError(f"smoother.window: must be an integer >= 2, got {self.window!r}")
        if self.robust not in (None, "huber", "cauchy"):
            raise ConfigError(f"smoother.robust: expected None, 'huber' or 'cauchy', got {self.robust!r}")
        if self.robust is not None and self.backend == "kalman":
            raise ConfigError("smoother.robust: the kalman backend has no robust loss; use isam2 or batch")
        _check_number("min_speed_mps", self.min_speed_mps, allow_zero=True)
        for name in ("q_yaw", "q_anchor", "q_anchor_yaw"):
            _check_number(name, getattr(self, name), allow_zero=True)
            if getattr(self, name) == 0 and self.backend != "kalman":
                raise ConfigError(f"smoother.{name}: the {self.backend} backend needs {name} > 0, got 0")
        for name in ("init_yaw_var", "init_yaw_rate_var", "anchor_sigma_xy_m", "anchor_sigma_yaw_rad",
                     "min_pose_sigma_m", "min_pose_sigma_rad"):
            _check_number(name, getattr(self, name))
        if self.lateral_sigma_mps is not None:
            _check_number("lateral_sigma_mps", self.lateral_sigma_mps, allow_zero=True)
        if not isinstance(self.anchor_turns, bool):
            raise ConfigError(f"smoother.anchor_turns: must be true or false, got {self.anchor_turns!r}")
        w = self.consistency_window
        if isinstance(w, bool) or not isinstance(w, int) or w < 0:
            raise ConfigError(f"smoother.consistency_window: must be an integer >= 0, got {w!r}")
        a = self.consistency_alpha
        if isinstance(a, bool) or not isinstance(a, int | float) or not 0.0 < a < 1.0:
            raise ConfigError(f"smoother.consistency_alpha: must be a number in (0, 1), got {a!r}")

    @property
    def pose_params(self) -> PoseParams:
        """The pose-tracking parameters the cores take."""
        return PoseParams(
            q_yaw=float(self.q_yaw), q_anchor=float(self.q_anchor), q_anchor_yaw=float(self.q_anchor_yaw),
            init_yaw_var=float(self.init_yaw_var), init_yaw_rate_var=float(self.init_yaw_rate_var),
            anchor_sigma_xy_m=float(self.anchor_sigma_xy_m),
            anchor_sigma_yaw_rad=float(self.anchor_sigma_yaw_rad),
            lateral_sigma_mps=float(self.lateral_sigma_mps) if self.lateral_sigma_mps else None,
            anchor_turns=self.anchor_turns,
        )


class Smoother:
    """Online fixed-lag estimator of ``[px, py, vx, vy]`` from planar position fixes, extended with the
    heading, yaw rate and map anchor by pose measurements.

    ``predict`` is a pure query (it never changes state), so asking for beliefs any number of times —
    in process or over the wire — cannot change what later updates return.
    """

    def __init__(self, config: SmootherConfig) -> None:
        self._config = config
        self._core = self._new_core()
        self._log: list[Entry] = []
        self._latest: Belief | None = None
        self._n_updates = 0
        w = config.consistency_window
        self._monitor = (
            ConsistencyMonitor(ConsistencyConfig(w, float(config.consistency_alpha))) if w > 0 else None
        )

    def _new_core(self) -> SmootherCore:
        cfg = self._config
        return BACKENDS[cfg.backend](
            q_c=float(cfg.q_c), window=cfg.window, init_pos_var=float(cfg.init_pos_var),
            init_vel_var=float(cfg.init_vel_var), robust=cfg.robust, robust_k=float(cfg.robust_k),
            pose=cfg.pose_params,
        )

    @property
    def config(self) -> SmootherConfig:
        """The validated settings this smoother runs with."""
        return self._config

    @property
    def backend(self) -> str:
        """Backend name, as in ``BACKENDS``."""
        return self._config.backend

    @property
    def core(self) -> SmootherCore:
        """The backend core (for diagnostics such as graph sizes; do not feed it directly)."""
        return self._core

    @property
    def latest(self) -> Belief | None:
        """The belief returned by the last accepted ``update``, or None before the first."""
        return self._latest

    @property
    def n_updates(self) -> int:
        """Number of accepted measurements (fixes and poses)."""
        return self._n_updates

    @property
    def pose_tracking(self) -> bool:
        """True once a pose measurement has been accepted (the state has heading and anchor)."""
        return self._core.pose_tracking

    @property
    def window_start(self) -> float | None:
        """Time (s) of the oldest kept state: measurements older than this are too old."""
        return self._log[0].t if self._log else None

    def update(
        self, t_s: float, xy: ArrayLike, sigma: float | None = None, *, cov: ArrayLike | None = None,
    ) -> Belief:
        """Apply the position measurement ``xy`` (2,) at ``t_s``; return the current belief (at the
        latest measurement time).

        ``sigma`` (m) overrides ``meas_sigma`` for this measurement; ``cov`` (2, 2) (m^2, symmetric,
        positive definite, finite) overrides both with a full measurement covariance, e.g. an along-track
        error ``sigma^2 I + s^2 h h^T``. ``t_s`` equal to the latest time is a second measurement of the
        same state; earlier but inside the window, it is inserted at its own time. Raises
        ``InvalidMeasurementError`` / ``TooOldError`` with the smoother unchanged.
        """
        t, z, s = validate_fix(t_s, xy, sigma)
        R = None if cov is None else validate_cov(cov)
        sigma_m = float(self._config.meas_sigma) if s is None else s
        fix = Fix(xy=z, sigma_m=sigma_m, cov=R)
        return self._accept(t, fix, self._fix_nis(t, fix))

    def update_pose(self, t_s: float, pose_xyyaw: ArrayLike, cov3: ArrayLike) -> Belief:
        """Apply a measurement of the map frame's world pose ``(x m, y m, yaw rad)`` at ``t_s`` with
        covariance ``cov3`` (3, 3); return the current belief (at the latest measurement time).

        The yaw is unwrapped against the predicted map yaw. The first pose starts pose tracking; a pose
        needs a position fix first (``NotInitializedError``). Bad input (non-finite, wrong shape, not
        positive definite, a sigma below the floors) raises ``InvalidMeasurementError``; older than the
        window ``TooOldError``; the smoother is unchanged in every case.
        """
        cfg = self._config
        floors = float(cfg.min_pose_sigma_m), float(cfg.min_pose_sigma_rad)
        t, z, c = validate_pose(t_s, pose_xyyaw, cov3, *floors)
        if self._latest is None:
            raise NotInitializedError("a pose measurement needs a position fix first")
        nis = (pose_nis(self.predict(t), z, c), 3) if self.pose_tracking and self._in_order(t) else None
        return self._accept(t, RawPose(z=z, cov=c), nis)

    def update_many(
        self, fixes: Sequence[tuple[float, Fix]], headings: Sequence[float] | None = None
    ) -> Belief:
        """Apply validated position fixes ``(t_s, Fix)`` in order; return the belief after the last.
        ``headings``: the nominal heading before each fix when the caller carried it already
        (``estimator.gate.carried``; by default ``heading_chain`` computes it).

        In-order fixes (times non-decreasing, at or after the latest) of a started 4-state track without
        a robust loss go in one core update per ``window - 1`` new times (``estimator.gate``: the same
        graph, the same heading chain; equal to one ``update`` per fix to rounding); anything else, and a
        single fix (and every fix while the consistency monitor is on, which scores each), goes one
        ``update`` at a time, bit for bit as ``update``."""
        latest, apply_fixes = self._latest, getattr(self._core, "apply_fixes", None)
        times = [t for t, _ in fixes]
        if (
            self._monitor is not None or len(fixes) < 2 or latest is None or apply_fixes is None
            or self.pose_tracking or self._config.robust is not None or times[0] < latest.t
            or any(b < a for a, b in itertools.pairwise(times))
        ):
            for t, fix in fixes:
                belief = self._accept(t, fix, self._fix_nis(t, fix))
            return belief
        if headings is None:
            headings = heading_chain(latest, list(fixes))
        entries = [Entry(t, f, h) for (t, f), h in zip(fixes, headings, strict=True)]
        for chunk in new_time_chunks(entries, latest.t, self._config.window - 1):
            apply_fixes([(e.t, e.meas) for e in chunk])
            self._log = trim([*self._log, *chunk], self._config.window)
        mean, P = self._core.estimate()
        self._latest = self._belief(self._log[-1], mean, P)
        self._n_updates += len(fixes)
        return self._latest

    def _fix_nis(self, t: float, fix: Fix) -> tuple[float, int] | None:
        """The monitor's (NIS, dof) of an in-order fix against the prediction; None when not scored."""
        if not self._in_order(t):
            return None
        R = fix.sigma_m**2 * np.eye(2) if fix.cov is None else fix.cov
        return fix_nis(self.predict(t), fix.xy, R), 2

    def _in_order(self, t: float) -> bool:
        """The monitor scores measurements at or after the latest time (a late one's prediction is
        not the one the model made before it)."""
        return self._monitor is not None and self._latest is not None and t >= self._latest.t

    def _accept(self, t: float, meas: Fix | RawPose, nis: tuple[float, int] | None = None) -> Belief:
        latest = self._latest
        start = self.window_start
        if start is not None and t < start:
            raise TooOldError(f"measurement at t={t!r} is older than the window (oldest state t={start!r})")
        if latest is None or t >= latest.t:
            heading = 0.0 if latest is None else latest.heading_rad
            entry = Entry(t, meas, heading)
            apply_entry(self._core, entry, t if latest is None else latest.t, heading, self._min_speed)
            self._log = trim([*self._log, entry], self._config.window)
        else:
            self._core, self._log = self._reapply(Entry(t, meas))
        if nis is not None and self._monitor is not None:
            self._monitor.add(*nis)
        mean, P = self._core.estimate()
        self._latest = self._belief(self._log[-1], mean, P)
        self._n_updates += 1
        return self._latest

    @property
    def _min_speed(self) -> float:
        return float(self._config.min_speed_mps)

    def _reapply(self, new: Entry) -> tuple[SmootherCore, list[Entry]]:
        """A fresh core from the checkpoint with the window's log (``new`` inserted after every entry at
        or before its time) re-applied in order; the smoother itself is untouched until it returns."""
        idx = bisect.bisect_right([e.t for e in self._log], new.t)
        log = [*self._log[:idx], new, *self._log[idx:]]
        ckpt = self._core.checkpoint()
        core = self._new_core()
        t_core = log[0].t
        heading = 0.0
        if ckpt is not None:
            core.restore(ckpt)
            heading = log[0].heading_before
        replayed = []
        for entry in log:
            replayed.append(replace(entry, heading_before=heading))
            heading = apply_entry(core, entry, t_core, heading, self._min_speed)
            t_core = entry.t
        return core, trim(replayed, self._config.window)

    def _belief(self, last: Entry, mean: np.ndarray, P: np.ndarray) -> Belief:
        cfg = self._config
        common = dict(
            t=last.t, q_c=float(cfg.q_c), prev_heading_rad=last.heading_before,
            min_speed_mps=float(cfg.min_speed_mps), backend=self.backend,
            consistency="" if self._monitor is None else self._monitor.status,
        )
        P = 0.5 * (P + P.T)
        if mean.shape[0] == 4:
            return Belief(mean=mean, cov=P, **common)  # type: ignore[arg-type]
        return Belief(
            mean=mean[:4], cov=P[:4, :4], full_mean=mean, full_cov=P, q_yaw=float(cfg.q_yaw),
            q_anchor=float(cfg.q_anchor), q_anchor_yaw=float(cfg.q_anchor_yaw), anchor_turns=cfg.anchor_turns,
            **common,  # type: ignore[arg-type]
        )

    def predict(self, t_s: float) -> Belief:
        """Belief at ``t_s`` >= the latest measurement time: the current belief itself at that time, else
        its closed-form prediction (whose ``prev_heading_rad`` is the current belief's heading)."""
        latest = self._latest
        if latest is None:
            raise NotInitializedError("no measurement yet: cannot predict")
        if isinstance(t_s, bool) or not isinstance(t_s, int | float | np.floating | np.integer):
            raise TimeOrderError(f"prediction time must be a number, got {t_s!r}")
        t = float(t_s)
        if t == latest.t:
            return latest
        return latest.predict(t)


@overload
def make_smoother(backend: SmootherConfig, /) -> Smoother: ...


@overload
def make_smoother(
    backend: str = "isam2", *, q_c: float, meas_sigma: float, window: int = 10, init_pos_var: float = 1.0,
    init_vel_var: float = 1.0, robust: RobustLoss | None = None, robust_k: float = 1.345,
    min_speed_mps: float = DEFAULT_MIN_SPEED_MPS, **pose_params: float,
) -> Smoother: ...


def make_smoother(
    backend: str | SmootherConfig = "isam2", *, q_c: float | None = None, meas_sigma: float | None = None,
    window: int = 10, init_pos_var: float = 1.0, init_vel_var: float = 1.0, robust: RobustLoss | None = None,
    robust_k: float = 1.345, min_speed_mps: float = DEFAULT_MIN_SPEED_MPS, **pose_params: float,
) -> Smoother:
    """A smoother from a ``SmootherConfig``, or from a backend name and keyword parameters.

    ``make_smoother(cfg)`` or ``make_smoother("batch", q_c=0.01, meas_sigma=0.1, window=10)``; the
    pose-tracking settings (``q_yaw``, ``q_anchor``, ...) are further keywords. Mixing a config with
    non-default keywords, omitting ``q_c`` / ``meas_sigma``, or an unknown keyword raises ``ConfigError``.
    """
    if isinstance(backend, SmootherConfig):
        given = (q_c, meas_sigma, window, init_pos_var, init_vel_var, robust, robust_k, min_speed_mps)
        if given != (None, None, 10, 1.0, 1.0, None, 1.345, DEFAULT_MIN_SPEED_MPS) or pose_params:
            raise ConfigError("make_smoother: pass either a SmootherConfig or keyword parameters, not both")
        return Smoother(backend)
    if not isinstance(backend, str):
        raise ConfigError(f"make_smoother: backend must be a name or a SmootherConfig, got {backend!r}")
    if q_c is None or meas_sigma is None:
        raise ConfigError("make_smoother: q_c and meas_sigma are required with a backend name")
    known = set(SmootherConfig.__dataclass_fields__)
    unknown = sorted(set(pose_params) - known)
    if unknown:
        raise ConfigError(f"make_smoother: unknown parameter {unknown[0]!r}")
    return Smoother(SmootherConfig(
        backend=backend, q_c=q_c, meas_sigma=meas_sigma, window=window, init_pos_var=init_pos_var,
        init_vel_var=init_vel_var, robust=robust, robust_k=robust_k, min_speed_mps=min_speed_mps,
        **pose_params,  # type: ignore[arg-type]
    ))
