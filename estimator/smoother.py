"""Fixed-lag smoother facade, its typed config, the backend registry and ``make_smoother``.

A ``Smoother`` is one small facade composed of a replaceable *core* (the math of one backend):

1. validate the measurement completely (before any state is touched, so a rejected input leaves the
   smoother unchanged and working);
2. hand it to the core: the first measurement initializes, a later time adds a state, the same time
   adds a second measurement of the latest state (two sources);
3. wrap the core's ``(mean, cov)`` of the latest state into a ``Belief`` that carries the heading
   continuity (``prev_heading_rad`` = heading of the previously returned belief).

Every backend's latest belief equals the Kalman filter over *all* measurements (fixed-lag smoothers
marginalize dropped states into a prior instead of forgetting them), so ``kalman`` is the exact
reference. Adding a backend is one module with a core class plus one line in ``BACKENDS``.

The GTSAM cores import ``gtsam`` only when constructed, so ``import estimator`` stays light enough for
a planner process.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Protocol, overload

import numpy as np
from numpy.typing import ArrayLike

from estimator.batch import BatchCore
from estimator.belief import DEFAULT_MIN_SPEED_MPS, Belief
from estimator.errors import ConfigError, InvalidMeasurementError, NotInitializedError, TimeOrderError
from estimator.isam2 import Isam2Core
from estimator.kalman import KalmanCore

RobustLoss = Literal["huber", "cauchy"]


class SmootherCore(Protocol):
    """The math of one backend. Inputs are already validated by ``Smoother``; each call returns the
    ``(mean (4,), cov (4, 4))`` of the latest state. The measurement noise is ``sigma_m^2 I``, or the
    symmetric positive definite (2, 2) ``cov`` when given (then ``sigma_m`` is ignored)."""

    def initialize(
        self, t_s: float, xy: np.ndarray, sigma_m: float, cov: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """First measurement: prior ``[xy, 0, 0]``, then ``xy`` applied as a measurement."""
        ...

    def add_state(
        self, t_s: float, xy: np.ndarray, sigma_m: float, cov: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """A new state at ``t_s`` > the latest time, linked by the WNOA prior, measured by ``xy``."""
        ...

    def add_measurement(
        self, xy: np.ndarray, sigma_m: float, cov: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Another measurement of the latest state (same timestamp, e.g. a second source)."""
        ...


class CoreFactory(Protocol):
    """Constructor signature every core class has (plain arguments, no config object)."""

    def __call__(
        self, *, q_c: float, window: int, init_pos_var: float, init_vel_var: float,
        robust: RobustLoss | None, robust_k: float,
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
    prior. ``robust`` wraps every measurement in a Huber or Cauchy loss with parameter ``robust_k``
    (in units of sigma); the ``kalman`` backend has no robust variant.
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


def _validate_measurement(t_s: object, xy: object, sigma: object) -> tuple[float, np.ndarray, float | None]:
    """Checked ``(t_s, xy (2,), sigma or None)``; raises ``InvalidMeasurementError`` with one line."""
    if isinstance(t_s, bool) or not isinstance(t_s, int | float | np.floating | np.integer):
        raise InvalidMeasurementError(f"measurement time must be a number, got {t_s!r}")
    t = float(t_s)
    if not math.isfinite(t):
        raise InvalidMeasurementError(f"measurement time must be finite, got {t!r}")
    try:
        z = np.array(xy, dtype=float)
    except (TypeError, ValueError):
        raise InvalidMeasurementError(f"measurement xy must be 2 numbers, got {xy!r}") from None
    if z.shape != (2,):
        raise InvalidMeasurementError(f"measurement xy must have shape (2,), got {z.shape}")
    if not np.all(np.isfinite(z)):
        raise InvalidMeasurementError(f"measurement xy must be finite, got {z.tolist()}")
    if sigma is None:
        return t, z, None
    if isinstance(sigma, bool) or not isinstance(sigma, int | float | np.floating | np.integer):
        raise InvalidMeasurementError(f"measurement sigma must be a number, got {sigma!r}")
    s = float(sigma)
    if not math.isfinite(s) or s <= 0:
        raise InvalidMeasurementError(f"measurement sigma must be finite and > 0, got {s!r}")
    return t, z, s


#: Relative asymmetry tolerated in a measurement covariance (a covariance computed in floating point,
#: e.g. sigma^2 I + s^2 h h^T, is symmetric only to rounding); it is symmetrized afterwards.
_SYMMETRY_RTOL = 1e-9


def _validate_cov(cov: object) -> np.ndarray:
    """Checked (2, 2) measurement covariance, exactly symmetrized; raises ``InvalidMeasurementError``."""
    try:
        c = np.array(cov, dtype=float)
    except (TypeError, ValueError):
        raise InvalidMeasurementError(f"measurement cov must be 2x2 numbers, got {cov!r:.80}") from None
    if c.shape != (2, 2):
        raise InvalidMeasurementError(f"measurement cov must have shape (2, 2), got {c.shape}")
    if not np.all(np.isfinite(c)):
        raise InvalidMeasurementError(f"measurement cov must be finite, got {c.tolist()}")
    if abs(c[0, 1] - c[1, 0]) > _SYMMETRY_RTOL * float(np.max(np.abs(c))):
        raise InvalidMeasurementError(f"measurement cov must be symmetric, got {c.tolist()}")
    c = 0.5 * (c + c.T)
    # Sylvester's criterion for 2x2: both leading minors positive <=> positive definite.
    if not (c[0, 0] > 0.0 and c[0, 0] * c[1, 1] - c[0, 1] * c[1, 0] > 0.0):
        raise InvalidMeasurementError(f"measurement cov must be positive definite, got {c.tolist()}")
    return c


class Smoother:
    """Online fixed-lag estimator of ``[px, py, vx, vy]`` from planar position measurements.

    ``predict`` is a pure query (it never changes state), so asking for beliefs any number of times —
    in process or over the wire — cannot change what later updates return.
    """

    def __init__(self, config: SmootherConfig) -> None:
        self._config = config
        self._core = BACKENDS[config.backend](
            q_c=float(config.q_c), window=config.window, init_pos_var=float(config.init_pos_var),
            init_vel_var=float(config.init_vel_var), robust=config.robust, robust_k=float(config.robust_k),
        )
        self._latest: Belief | None = None
        self._n_updates = 0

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
        """Number of accepted measurements."""
        return self._n_updates

    def update(
        self, t_s: float, xy: ArrayLike, sigma: float | None = None, *, cov: ArrayLike | None = None,
    ) -> Belief:
        """Apply the position measurement ``xy`` (2,) at ``t_s``; return the current belief at ``t_s``.

        ``sigma`` (m) overrides ``meas_sigma`` for this measurement; ``cov`` (2, 2) (m^2, symmetric,
        positive definite, finite) overrides both with a full measurement covariance, e.g. an along-track
        error ``sigma^2 I + s^2 h h^T``. ``t_s`` equal to the latest time is a second measurement of the
        same state. Raises ``InvalidMeasurementError`` / ``TimeOrderError`` with the smoother unchanged.
        """
        t, z, s = _validate_measurement(t_s, xy, sigma)
        R = None if cov is None else _validate_cov(cov)
        sigma_m = float(self._config.meas_sigma) if s is None else s
        latest = self._latest
        if latest is not None and t < latest.t:
            raise TimeOrderError(f"measurement at t={t!r} is older than the latest one at t={latest.t!r}")
        if latest is None:
            mean, P = self._core.initialize(t, z, sigma_m, R)
        elif t > latest.t:
            mean, P = self._core.add_state(t, z, sigma_m, R)
        else:
            mean, P = self._core.add_measurement(z, sigma_m, R)
        cfg = self._config
        self._latest = Belief(
            t=t, mean=mean, cov=0.5 * (P + P.T), q_c=float(cfg.q_c),
            prev_heading_rad=0.0 if latest is None else latest.heading_rad,
            min_speed_mps=float(cfg.min_speed_mps), backend=self.backend,
        )
        self._n_updates += 1
        return self._latest

    def predict(self, t_s: float) -> Belief:
        """Belief at ``t_s`` >= the latest measurement time: the current belief itself at that time, else
        its closed-form WNOA prediction (whose ``prev_heading_rad`` is the current belief's heading)."""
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
    min_speed_mps: float = DEFAULT_MIN_SPEED_MPS,
) -> Smoother: ...


def make_smoother(
    backend: str | SmootherConfig = "isam2", *, q_c: float | None = None, meas_sigma: float | None = None,
    window: int = 10, init_pos_var: float = 1.0, init_vel_var: float = 1.0, robust: RobustLoss | None = None,
    robust_k: float = 1.345, min_speed_mps: float = DEFAULT_MIN_SPEED_MPS,
) -> Smoother:
    """A smoother from a ``SmootherConfig``, or from a backend name and keyword parameters.

    ``make_smoother(cfg)`` or ``make_smoother("batch", q_c=0.01, meas_sigma=0.1, window=10)``. Mixing a
    config with non-default keywords, or omitting ``q_c`` / ``meas_sigma``, raises ``ConfigError``.
    """
    if isinstance(backend, SmootherConfig):
        given = (q_c, meas_sigma, window, init_pos_var, init_vel_var, robust, robust_k, min_speed_mps)
        if given != (None, None, 10, 1.0, 1.0, None, 1.345, DEFAULT_MIN_SPEED_MPS):
            raise ConfigError("make_smoother: pass either a SmootherConfig or keyword parameters, not both")
        return Smoother(backend)
    if not isinstance(backend, str):
        raise ConfigError(f"make_smoother: backend must be a name or a SmootherConfig, got {backend!r}")
    if q_c is None or meas_sigma is None:
        raise ConfigError("make_smoother: q_c and meas_sigma are required with a backend name")
    return Smoother(SmootherConfig(
        backend=backend, q_c=q_c, meas_sigma=meas_sigma, window=window, init_pos_var=init_pos_var,
        init_vel_var=init_vel_var, robust=robust, robust_k=robust_k, min_speed_mps=min_speed_mps,
    ))
