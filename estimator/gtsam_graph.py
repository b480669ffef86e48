"""Graph building shared by the GTSAM fixed-lag backends (``isam2``, ``batch``).

Per state k: a Point2 key ``X(k)`` (position) and a 2-vector key ``V(k)`` (velocity). The first state
gets priors on both (position at the first measurement, zero velocity); every new state is linked to
the previous one by a ``WnoaMotionFactorPoint2`` in the same update (the incremental smoother is
fragile with keys that have no factor yet, and with prior-only variables). A measurement is a
``PriorFactorPoint2`` on ``X(k)`` (isotropic sigma, or a full 2x2 covariance), optionally wrapped in a
Huber / Cauchy robust loss.

Pose tracking (``estimator.gtsam_pose``): the first pose measurement adds the heading, yaw-rate and
anchor keys to its state with their priors; every later state is linked by the three motion factors.

Out of order: the smoother facade re-filters from ``checkpoint()``: a prior on the oldest kept state
summarizing everything older than the window, restored into a fresh smoother, then the window's
measurements re-applied in time order. The core keeps that prior itself: the factors it added per state
are recorded, and once states have left the window they are eliminated (QR,
``eliminatePartialSequential``) into ``LinearContainerFactor``s on the oldest kept state, lazily: when a
checkpoint is asked for, or every ``window`` dropped states. (The ISAM2 smoother's own marginal factor is not
reusable: it is centred on the smoothed estimate, which already contains the window's data.) Exact,
because the model is linear; with a robust loss the dropped state is linearized at its estimate.

Window: the smoothers marginalize keys whose timestamp is older than ``newest - lag``. We give each
key its state *index* k as timestamp (not its time in seconds) and ``lag = window - 1``, so exactly
``window`` states are kept whatever the Δt between measurements. The motion factors still use the
real times in seconds.

``gtsam`` is imported only when a core is constructed, so importing this module stays cheap.
"""

from __future__ import annotations

import importlib
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from estimator.errors import ConfigError
from estimator.gtsam_pose import augmentation, lateral_factor, merge, motion, pose_factor, pose_keys
from estimator.measurements import Fix, Measurement
from estimator.pose_model import PoseParams, lateral_prediction


def load_gtsam() -> ModuleType:
    """The ``gtsam`` module, imported on first use (a planner process must never load it)."""
    return importlib.import_module("gtsam")


def state_cov_from_joint(joint: Any, x_key: int, v_key: int) -> np.ndarray:
    """4x4 covariance in state order ``[px, py, vx, vy]`` from a GTSAM ``JointMarginal`` over (X, V).

    Read block by block with ``at``: ``fullMatrix()`` orders blocks by sorted key value, and the
    ``v`` symbols sort before the ``x`` symbols, which would silently swap position and velocity.
    """
    pv = np.asarray(joint.at(x_key, v_key))
    cov = np.empty((4, 4))  # filled block by block: np.block costs more than the marginal at this size
    cov[:2, :2] = joint.at(x_key, x_key)
    cov[:2, 2:] = pv
    cov[2:, :2] = pv.T
    cov[2:, 2:] = joint.at(v_key, v_key)
    return 0.5 * (cov + cov.T)


def cov_from_joint(joint: Any, keys: list[int]) -> np.ndarray:
    """Covariance in the order of ``keys`` from a GTSAM ``JointMarginal``, read block by block."""
    diag = [np.atleast_2d(np.asarray(joint.at(a, a))) for a in keys]
    offsets = np.cumsum([0, *(d.shape[0] for d in diag)])
    cov = np.zeros((offsets[-1], offsets[-1]))
    for i, a in enumerate(keys):
        cov[offsets[i]:offsets[i + 1], offsets[i]:offsets[i + 1]] = diag[i]
        for j in range(i + 1, len(keys)):
            block = np.atleast_2d(np.asarray(joint.at(a, keys[j])))
            cov[offsets[i]:offsets[i + 1], offsets[j]:offsets[j + 1]] = block
            cov[offsets[j]:offsets[j + 1], offsets[i]:offsets[i + 1]] = block.T
    return 0.5 * (cov + cov.T)


@dataclass(frozen=True, eq=False)
class GtsamCheckpoint:
    """Linear factors on state ``k`` (at ``t``) summarizing everything older, the values of its keys
    they involve, and whether pose tracking had started before that state."""

    k: int
    t: float
    factors: list[Any]
    values: Any
    tracking: bool


@dataclass(eq=False)
class _StateRecord:
    """What this core added for one kept state: ``motion`` links it to the previous state (already in
    the checkpoint once that state is dropped), ``local``
    holds its measurements and priors; ``tracking_in`` says whether the previous state had pose keys."""

    k: int
    t: float
    tracking_in: bool
    motion: list[Any]
    local: list[Any]


class FixedLagCore:
    """Common update logic; subclasses build the smoother and extract the covariances."""

    def __init__(
        self, *, q_c: float, window: int, init_pos_var: float, init_vel_var: float,
        robust: str | None = None, robust_k: float = 1.345, pose: PoseParams | None = None,
    ) -> None:
        self._gtsam = load_gtsam()
        self._q_psd = np.array([q_c, q_c])
        self._pose = PoseParams() if pose is None else pose
        self._window = window
        self._init_pos_sigma = float(np.sqrt(init_pos_var))
        self._init_vel_sigma = float(np.sqrt(init_vel_var))
        self._robust = robust
        self._robust_k = robust_k
        self._k = -1
        self._t = 0.0
        self._mean = np.zeros(4)
        self._aug_from: int | None = None  # first state with pose keys
        self._records: deque[_StateRecord] = deque()
        self._dropped: list[tuple[_StateRecord, Any]] = []  # marginalized, not yet in the checkpoint
        self._ckpt: GtsamCheckpoint | None = None
        self._smoother = self._make_smoother(float(window - 1))

    # -- hooks -------------------------------------------------------------------------------------
    def _make_smoother(self, lag: float) -> Any:
        raise NotImplementedError

    def _covariance(self, x_key: int, v_key: int) -> np.ndarray:
        raise NotImplementedError

    def _covariance_full(self, keys: list[int]) -> np.ndarray:
        raise NotImplementedError

    # -- keys and factors --------------------------------------------------------------------------
    def _keys(self, k: int) -> tuple[int, int]:
        g = self._gtsam
        return int(g.symbol("x", k)), int(g.symbol("v", k))

    def _state_keys(self, k: int, tracking: bool) -> list[int]:
        keys = list(self._keys(k))
        return keys + list(pose_keys(self._gtsam, k)) if tracking else keys

    def _measurement_factor(self, x_key: int, xy: np.ndarray, sigma_m: float, cov: np.ndarray | None) -> Any:
        g = self._gtsam
        # A full covariance whitens by its Cholesky factor, so the robust loss below sees the Mahalanobis
        # residual and robust_k stays "in units of sigma" along every axis.
        if cov is None:
            noise = g.noiseModel.Isotropic.Sigma(2, sigma_m)
        else:
            # smart=False: the "smart" constructor turns a matrix with off-diagonals below 1e-9 into a
            # Diagonal model, silently dropping small correlations (1e-9 off the Kalman answer).
            noise = g.noiseModel.Gaussian.Covariance(np.asarray(cov, dtype=float), False)
        if self._robust == "huber":
            noise = g.noiseModel.Robust.Create(g.noiseModel.mEstimator.Huber.Create(self._robust_k), noise)
        elif self._robust == "cauchy":
            noise = g.noiseModel.Robust.Create(g.noiseModel.mEstimator.Cauchy.Create(self._robust_k), noise)
        return g.PriorFactorPoint2(x_key, np.asarray(xy, dtype=float), noise)

    # -- the core protocol -------------------------------------------------------------------------
    @property
    def pose_tracking(self) -> bool:
        """True once the state has been augmented by a pose measurement."""
        return self._aug_from is not None

    def mean(self) -> np.ndarray:
        """Mean of the latest state, (4,) or (9,)."""
        return self._mean.copy()

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean and covariance of the latest state (the 4x4 or 9x9 joint marginal)."""
        if self._aug_from is None:
            return self._mean.copy(), self._covariance(*self._keys(self._k))
        return self._mean.copy(), self._covariance_full(self._state_keys(self._k, True))

    def apply(self, t_s: float, m: Measurement) -> None:
        """Apply ``m`` at ``t_s`` >= the latest time: the first fix initializes, a later time adds a state
        linked by the motion factors, the latest time adds a factor to the latest state."""
        if self._k < 0:
            if not isinstance(m, Fix):
                raise ConfigError("the first measurement must be a position fix")
            self._initialize(t_s, m)
            return
        g = self._gtsam
        if t_s > self._t:
            graph, values, stamps, k = self._new_state(t_s)
            self._records.append(_StateRecord(k, t_s, self._aug_from is not None, _factors(graph), []))
        else:
            graph, values, stamps, k = g.NonlinearFactorGraph(), g.Values(), {}, self._k
        n_motion = graph.size()
        x_key, _ = self._keys(k)
        if isinstance(m, Fix):
            graph.add(self._measurement_factor(x_key, m.xy, m.sigma_m, m.cov))
        else:
            if m.start_heading_rad is not None:
                if self._aug_from is not None:
                    raise ConfigError("pose tracking has already started")
                gr, va, st = augmentation(g, k, m.start_heading_rad, self._pose)
                graph.push_back(gr)
                values.insert(va)
                stamps.update(st)
                self._aug_from = k
                # linearized at the augmented state: the heading prior and the current velocity (a new
                # state's prediction keeps the previous velocity)
                self._add_lateral(graph, k, m.start_heading_rad, self._mean[2:4].copy())
            elif self._aug_from is None:
                raise ConfigError("the first pose measurement must start pose tracking")
            t_key, _, b_key = pose_keys(g, k)
            graph.add(pose_factor(g, x_key, t_key, b_key, m.z, m.cov))
        self._records[-1].local.extend(_factors(graph)[n_motion:])
        self._run(graph, values, stamps, k, t_s)

    def apply_fixes(self, fixes: Sequence[tuple[float, Fix]]) -> None:
        """Apply in-order position fixes ``(t_s, fix)`` (times non-decreasing, the first at or after the
        latest; at most ``window - 1`` new times) in one smoother update: a state per new time linked by
        the motion factor, a factor per fix. The same graph as one ``apply`` per fix, solved at once."""
        if self._k < 0 or self._aug_from is not None:
            raise ConfigError("apply_fixes needs a started core without pose tracking")
        g = self._gtsam
        graph, values, stamps = g.NonlinearFactorGraph(), g.Values(), {}
        k, t, mean = self._k, self._t, self._mean.copy()
        est = self._smoother.calculateEstimate()  # once: the dropped states' estimates (linearization)
        for t_s, m in fixes:
            if t_s > t:
                if len(self._records) == self._window:
                    self._drop_oldest(est)  # this update marginalizes the oldest state
                (x_prev, v_prev), (x_new, v_new) = self._keys(k), self._keys(k + 1)
                link = g.WnoaMotionFactorPoint2(
                    g.StateData(x_prev, v_prev, t), g.StateData(x_new, v_new, t_s), self._q_psd
                )
                graph.add(link)
                mean[:2] += (t_s - t) * mean[2:4]  # linearized at the prediction, as in apply
                values.insert(x_new, mean[:2].copy())
                values.insert(v_new, mean[2:4].copy())
                stamps.update({x_new: float(k + 1), v_new: float(k + 1)})
                k, t = k + 1, t_s
                self._records.append(_StateRecord(k, t_s, False, [link], []))
            factor = self._measurement_factor(self._keys(k)[0], m.xy, m.sigma_m, m.cov)
            graph.add(factor)
            self._records[-1].local.append(factor)
        self._run(graph, values, stamps, k, t)

    def _initialize(self, t_s: float, m: Fix) -> None:
        """State 0: priors on X(0) and V(0), then the first measurement."""
        g = self._gtsam
        x0, v0 = self._keys(0)
        xy = m.xy
        graph = g.NonlinearFactorGraph()
        graph.add(g.PriorFactorPoint2(x0, xy, g.noiseModel.Isotropic.Sigma(2, self._init_pos_sigma)))
        graph.add(g.PriorFactorVector(v0, np.zeros(2), g.noiseModel.Isotropic.Sigma(2, self._init_vel_sigma)))
        graph.add(self._measurement_factor(x0, xy, m.sigma_m, m.cov))
        values = g.Values()
        values.insert(x0, np.asarray(xy, dtype=float))
        values.insert(v0, np.zeros(2))
        self._records.append(_StateRecord(0, t_s, False, [], _factors(graph)))
        self._run(graph, values, {x0: 0.0, v0: 0.0}, 0, t_s)

    def _new_state(self, t_s: float) -> tuple[Any, Any, dict[int, float], int]:
        """State k+1 at ``t_s`` linked to state k by the WNOA factor (and, with pose tracking, the
        heading and anchor factors), its keys initialized at the prediction."""
        g = self._gtsam
        if len(self._records) == self._window:
            self._drop_oldest()  # this update marginalizes the oldest state
        x_prev, v_prev = self._keys(self._k)
        k = self._k + 1
        x_new, v_new = self._keys(k)
        graph = g.NonlinearFactorGraph()
        graph.add(g.WnoaMotionFactorPoint2(
            g.StateData(x_prev, v_prev, self._t), g.StateData(x_new, v_new, t_s), self._q_psd,
        ))
        # The prediction is the natural linearization point; with a robust loss it is also what the
        # first reweighting sees, so an outlier is judged against the motion model, not against itself.
        dt = t_s - self._t
        values = g.Values()
        values.insert(x_new, self._mean[:2] + dt * self._mean[2:4])
        values.insert(v_new, self._mean[2:4].copy())
        stamps = {x_new: float(k), v_new: float(k)}
        if self._aug_from is not None:
            graph, values, stamps = merge(
                g, [(graph, values, stamps), motion(g, self._k, self._t, k, t_s, self._mean, self._pose)]
            )
            # with the motion factors: part of the state's prior, folded into its checkpoint
            self._add_lateral(graph, k, *lateral_prediction(self._mean, dt))
        return graph, values, stamps, k

    def _add_lateral(self, graph: Any, k: int, theta0: float, v0: np.ndarray) -> None:
        """State ``k``'s lateral-velocity factor linearized at ``(theta0, v0)`` (nothing when off)."""
        sigma = self._pose.lateral_sigma_mps
        if sigma:
            t_key = pose_keys(self._gtsam, k)[0]
            graph.add(lateral_factor(self._gtsam, self._keys(k)[1], t_key, theta0, v0, sigma))

    def _run(self, graph: Any, values: Any, timestamps: dict[int, float], k: int, t_s: float) -> None:
        self._smoother.update(graph, values, timestamps)
        self._k, self._t = k, t_s
        x_key, v_key = self._keys(k)
        if self._aug_from is None:
            pos = np.asarray(self._smoother.calculateEstimatePoint2(x_key), dtype=float)
            vel = np.asarray(self._smoother.calculateEstimateVector(v_key), dtype=float)
            self._mean = np.concatenate([pos, vel])
            return
        est = self._exact_estimate()
        parts = [est.atPoint2(x_key), *(est.atVector(key) for key in (v_key, *pose_keys(self._gtsam, k)))]
        self._mean = np.concatenate([np.asarray(p, dtype=float) for p in parts])

    def _exact_estimate(self) -> Any:
        """The full solution of the current graph (hook: ISAM2's partial back-substitution differs)."""
        return self._smoother.calculateEstimate()

    # -- checkpoints (out-of-order insertion) ------------------------------------------------------
    def checkpoint(self) -> GtsamCheckpoint | None:
        """The prior on the oldest kept state from everything older (None: nothing dropped yet)."""
        self._fold()
        return self._ckpt

    def _estimate_of(self, key: int, k: int) -> np.ndarray:
        if key == self._keys(k)[0]:
            return np.asarray(self._smoother.calculateEstimatePoint2(key), dtype=float)
        return np.asarray(self._smoother.calculateEstimateVector(key), dtype=float)

    def _has_pose_keys(self, k: int) -> bool:
        return self._aug_from is not None and self._aug_from <= k

    def _drop_oldest(self, est: Any = None) -> None:
        """The oldest state leaves the window in this update: keep its factors and its estimate (the
        linearization point; only a robust loss cares; ``est``: the smoother's ``Values``, when read
        already) until the checkpoint is next needed."""
        old = self._records.popleft()
        values = self._gtsam.Values()
        keys = self._state_keys(old.k, self._has_pose_keys(old.k))
        if est is not None and len(keys) == 2:
            values.insert(keys[0], np.asarray(est.atPoint2(keys[0]), dtype=float))
            values.insert(keys[1], np.asarray(est.atVector(keys[1]), dtype=float))
        else:
            for key in keys:
                values.insert(key, self._estimate_of(key, old.k))
        self._dropped.append((old, values))
        if len(self._dropped) >= self._window:  # bounded memory; amortized over `window` updates
            self._fold()

    def _fold(self) -> None:
        """Eliminate the dropped states (the previous checkpoint, their factors, the motion into the next
        state) into linear factors on the oldest kept state: the new checkpoint."""
        if not self._dropped:
            return
        g = self._gtsam
        nxt = self._records[0]
        graph = g.NonlinearFactorGraph()
        values = g.Values()
        for f in self._ckpt.factors if self._ckpt else []:
            graph.add(f)
        later = [rec for rec, _ in self._dropped[1:]] + [nxt]
        old_keys: list[int] = []
        for (rec, vals), following in zip(self._dropped, later, strict=True):
            for f in [*rec.local, *following.motion]:
                graph.add(f)
            values.insert(vals)
            old_keys += self._state_keys(rec.k, self._has_pose_keys(rec.k))
        keep = g.Values()
        for key in self._state_keys(nxt.k, nxt.tracking_in):
            keep.insert(key, self._estimate_of(key, nxt.k))
        values.insert(keep)
        _, remaining = graph.linearize(values).eliminatePartialSequential(old_keys, g.EliminateQR)
        factors = [g.LinearContainerFactor(remaining.at(i), keep) for i in range(remaining.size())
                   if remaining.at(i) is not None]
        self._ckpt = GtsamCheckpoint(nxt.k, nxt.t, factors, keep, nxt.tracking_in)
        self._dropped.clear()

    def restore(self, ckpt: GtsamCheckpoint) -> None:
        """Start from ``ckpt`` (a fresh core only); the next measurement at ``ckpt.t`` is on that state."""
        g = self._gtsam
        graph = g.NonlinearFactorGraph()
        for f in ckpt.factors:
            graph.add(f)
        keys = self._state_keys(ckpt.k, ckpt.tracking)
        if ckpt.tracking:
            self._aug_from = ckpt.k - 1  # pose tracking started before this state
        self._ckpt = ckpt
        self._records.append(_StateRecord(ckpt.k, ckpt.t, ckpt.tracking, [], []))
        self._run(graph, ckpt.values, {key: float(ckpt.k) for key in keys}, ckpt.k, ckpt.t)

    # -- diagnostics -------------------------------------------------------------------------------
    def graph_size(self) -> dict[str, int]:
        """``factor_slots`` (incl. empty ones), live ``factors`` and ``values`` held by the smoother."""
        factors = self._smoother.getFactors()
        return {
            "factor_slots": int(factors.size()),
            "factors": int(factors.nrFactors()),
            "values": int(self._smoother.calculateEstimate().size()),
        }


def _factors(graph: Any) -> list[Any]:
    return [graph.at(i) for i in range(graph.size())]
