"""The smoother contract: config validation, factory forms, backend swap, bad input, predict, heading."""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from est_helpers import GTSAM_BACKENDS, assert_beliefs_match, config, kalman_twin

from estimator import (
    BACKENDS,
    ConfigError,
    EstimatorError,
    InvalidMeasurementError,
    NotInitializedError,
    SmootherConfig,
    TimeOrderError,
    TooOldError,
    make_smoother,
)
from estimator.batch import BatchCore
from estimator.isam2 import Isam2Core
from estimator.kalman import KalmanCore

ALL = tuple(BACKENDS)


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"backend": "ekf"}, "smoother.backend"),
        ({"meas_sigma": 0.0}, "smoother.meas_sigma"),
        ({"meas_sigma": -0.1}, "smoother.meas_sigma"),
        ({"meas_sigma": math.nan}, "smoother.meas_sigma"),
        ({"q_c": -0.01}, "smoother.q_c"),
        ({"q_c": 0.0}, "smoother.q_c"),  # singular WNOA factor for the GTSAM backends
        ({"window": 1}, "smoother.window"),
        ({"window": 2.5}, "smoother.window"),
        ({"window": True}, "smoother.window"),
        ({"init_pos_var": 0.0}, "smoother.init_pos_var"),
        ({"init_vel_var": -1.0}, "smoother.init_vel_var"),
        ({"robust": "l1"}, "smoother.robust"),
        ({"robust": "huber", "robust_k": 0.0}, "smoother.robust_k"),
        ({"robust": "huber", "backend": "kalman"}, "smoother.robust"),
        ({"min_speed_mps": -1.0}, "smoother.min_speed_mps"),
        ({"q_c": "0.01"}, "smoother.q_c"),
    ],
)
def test_bad_config_is_a_one_line_config_error_naming_the_field(kw: dict[str, object], field: str) -> None:
    with pytest.raises(ConfigError) as exc:
        SmootherConfig(**kw)  # type: ignore[arg-type]
    assert str(exc.value).startswith(field) and "\n" not in str(exc.value)
    assert isinstance(exc.value, EstimatorError)


def test_kalman_accepts_zero_q_c_as_an_exact_constant_velocity_model() -> None:
    sm = make_smoother("kalman", q_c=0.0, meas_sigma=0.1)
    for k in range(5):
        sm.update(float(k), np.array([0.5 * k, 0.0]))
    b = sm.predict(10.0)
    np.testing.assert_allclose(b.mean, [5.0, 0.0, 0.5, 0.0], atol=1e-2)


def test_factory_forms_are_equivalent_and_validated() -> None:
    cfg = SmootherConfig(backend="batch", q_c=0.02, meas_sigma=0.2, window=4)
    a = make_smoother(cfg)
    b = make_smoother("batch", q_c=0.02, meas_sigma=0.2, window=4)
    assert a.config == b.config == cfg
    assert_beliefs_match(a.update(0.0, np.array([1.0, 2.0])), b.update(0.0, np.array([1.0, 2.0])), atol=0.0)
    with pytest.raises(ConfigError, match="required"):
        make_smoother("isam2", q_c=0.01)  # type: ignore[call-overload]
    with pytest.raises(ConfigError, match="not both"):
        make_smoother(cfg, window=5)  # type: ignore[call-overload]
    with pytest.raises(ConfigError, match="unknown backend"):
        make_smoother("ekf", q_c=0.01, meas_sigma=0.1)
    assert make_smoother(SmootherConfig()).backend == "isam2"  # the default backend


@pytest.mark.parametrize("backend", ALL)
def test_backend_swap_by_config_string(backend: str) -> None:
    sm = make_smoother(SmootherConfig(backend=backend))
    assert sm.backend == backend
    assert isinstance(sm.core, {"isam2": Isam2Core, "batch": BatchCore, "kalman": KalmanCore}[backend])
    assert sm.latest is None and sm.n_updates == 0
    b = sm.update(0.0, [0.0, 0.0])
    assert b.backend == backend and b.q_c == 0.010 and b.min_speed_mps == sm.config.min_speed_mps
    assert sm.latest is b and sm.n_updates == 1


def test_config_loads_from_a_toml_table_through_the_strict_loader() -> None:
    from mua_config import ConfigFileError, from_mapping

    cfg = from_mapping(SmootherConfig, {"backend": "batch", "window": 5, "robust": "cauchy"}, "estimator")
    assert (cfg.backend, cfg.window, cfg.robust, cfg.q_c) == ("batch", 5, "cauchy", 0.010)
    with pytest.raises(ConfigFileError, match="robust"):
        from_mapping(SmootherConfig, {"robust": "l1"}, "estimator")
    with pytest.raises(ConfigFileError, match="unknown backend"):
        from_mapping(SmootherConfig, {"backend": "ekf"}, "estimator")


def test_first_measurement_initializes_at_the_measurement_with_zero_velocity() -> None:
    """Prior N([z, 0, 0], diag(pv, pv, vv, vv)) then z as a measurement: closed-form posterior."""
    for backend in ALL:
        sm = make_smoother(backend, q_c=0.01, meas_sigma=0.5, init_pos_var=2.0, init_vel_var=3.0)
        b = sm.update(4.0, np.array([1.0, -1.0]))
        pos_var = 1.0 / (1.0 / 2.0 + 1.0 / 0.25)
        np.testing.assert_allclose(b.mean, [1.0, -1.0, 0.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(b.cov, np.diag([pos_var, pos_var, 3.0, 3.0]), atol=1e-12)
        assert b.t == 4.0 and b.prev_heading_rad == 0.0


BAD_MEASUREMENTS = [
    ((math.nan, [0.0, 0.0], None), InvalidMeasurementError),
    ((math.inf, [0.0, 0.0], None), InvalidMeasurementError),
    (("7", [0.0, 0.0], None), InvalidMeasurementError),
    ((True, [0.0, 0.0], None), InvalidMeasurementError),
    ((9.0, [math.nan, 0.0], None), InvalidMeasurementError),
    ((9.0, [0.0, math.inf], None), InvalidMeasurementError),
    ((9.0, [0.0, 0.0, 0.0], None), InvalidMeasurementError),
    ((9.0, [[0.0, 0.0]], None), InvalidMeasurementError),
    ((9.0, "ab", None), InvalidMeasurementError),
    ((9.0, [0.0, 0.0], 0.0), InvalidMeasurementError),
    ((9.0, [0.0, 0.0], -0.1), InvalidMeasurementError),
    ((9.0, [0.0, 0.0], math.nan), InvalidMeasurementError),
    ((9.0, [0.0, 0.0], "0.1"), InvalidMeasurementError),
    ((0.5, [0.0, 0.0], None), TooOldError),  # older than the window (window 3: oldest state t = 1)
]


@pytest.mark.parametrize("backend", ALL)
def test_bad_input_leaves_state_unchanged_and_smoother_keeps_matching_kalman(backend: str) -> None:
    sm = make_smoother(config(backend, window=3))
    ref = kalman_twin(sm)
    rng = np.random.default_rng(11)
    for k in range(4):
        z = rng.normal(size=2)
        sm.update(float(k), z)
        ref.update(float(k), z)
    before = sm.latest
    for args, kind in BAD_MEASUREMENTS:
        with pytest.raises(kind) as exc:
            sm.update(*args)  # type: ignore[arg-type]
        assert "\n" not in str(exc.value) and isinstance(exc.value, EstimatorError)
        assert sm.latest is before and sm.n_updates == 4
    for k in range(4, 12):  # still working, still exact
        z = rng.normal(size=2)
        assert_beliefs_match(sm.update(k + 0.5, z), ref.update(k + 0.5, z))
    assert sm.n_updates == 12


BAD_COVS = [
    [[0.01, 0.002], [0.0, 0.01]],  # asymmetric
    [[0.01, 0.02], [0.02, 0.01]],  # symmetric, indefinite
    [[0.0, 0.0], [0.0, 0.01]],  # singular (positive semi-definite only)
    [[-0.01, 0.0], [0.0, -0.01]],  # negative definite
    [[math.nan, 0.0], [0.0, 0.01]],
    [[0.01, 0.0], [0.0, math.inf]],
    [0.01, 0.0, 0.01],  # wrong shape (the wire's [xx, xy, yy] is not a matrix)
    [[0.01, 0.0, 0.0], [0.0, 0.01, 0.0]],
    0.01,
    "0.01",
    [["a", 0.0], [0.0, 0.01]],
]


@pytest.mark.parametrize("backend", ALL)
def test_bad_cov_leaves_state_unchanged_and_smoother_keeps_matching_kalman(backend: str) -> None:
    sm = make_smoother(config(backend, window=3))
    ref = kalman_twin(sm)
    cov_ok = np.array([[0.02, 0.005], [0.005, 0.01]])
    for k in range(4):
        z = np.array([0.4 * k, 0.1])
        sm.update(float(k), z, cov=cov_ok)
        ref.update(float(k), z, cov=cov_ok)
    before = sm.latest
    for bad in BAD_COVS:
        with pytest.raises(InvalidMeasurementError) as exc:
            sm.update(4.0, [1.6, 0.1], cov=bad)  # type: ignore[arg-type]
        assert "\n" not in str(exc.value) and "cov" in str(exc.value)
        assert sm.latest is before and sm.n_updates == 4
    with pytest.raises(InvalidMeasurementError):  # a bad sigma is still refused next to a good cov
        sm.update(4.0, [1.6, 0.1], -1.0, cov=cov_ok)
    assert sm.latest is before
    # rounding-level asymmetry (a computed covariance) is accepted and symmetrized
    nearly = cov_ok + np.array([[0.0, 1e-15], [0.0, 0.0]])
    assert_beliefs_match(sm.update(4.0, [1.6, 0.1], cov=nearly), ref.update(4.0, [1.6, 0.1], cov=cov_ok))
    for k in range(5, 10):  # still working, still exact
        z = np.array([0.4 * k, 0.1])
        assert_beliefs_match(sm.update(float(k), z, cov=cov_ok), ref.update(float(k), z, cov=cov_ok))


@pytest.mark.parametrize("backend", ALL)
def test_predict_semantics(backend: str) -> None:
    sm = make_smoother(config(backend))
    with pytest.raises(NotInitializedError):
        sm.predict(0.0)
    sm.update(0.0, np.array([0.0, 0.0]))
    cur = sm.update(1.0, np.array([0.5, 0.5]))
    assert sm.predict(1.0) is cur  # at the latest time: the current belief itself
    p = sm.predict(2.5)
    ref = cur.predict(2.5)
    assert_beliefs_match(p, ref, atol=0.0)
    assert p.prev_heading_rad == cur.heading_rad and p.backend == backend and p.q_c == cur.q_c
    with pytest.raises(TimeOrderError):
        sm.predict(0.5)
    with pytest.raises(TimeOrderError):
        sm.predict(math.nan)
    assert sm.latest is cur and sm.n_updates == 2  # predict is a pure query


@pytest.mark.parametrize("backend", ALL)
def test_heading_continuity_flows_through_the_returned_beliefs(backend: str) -> None:
    """prev_heading_rad of each belief = heading of the previous one; below the speed threshold the
    heading is kept, so a stopped object keeps the direction it arrived in (paper Sec. nominal heading)."""
    sm = make_smoother(config(backend, meas_sigma=0.01, min_speed_mps=0.1))
    beliefs = [sm.update(float(k), np.array([0.0, 0.5 * k])) for k in range(10)]  # moving along +y
    beliefs += [sm.update(float(k), np.array([0.0, 4.5])) for k in range(10, 40)]  # stopped
    assert beliefs[0].prev_heading_rad == 0.0
    for prev, cur in itertools.pairwise(beliefs):
        assert cur.prev_heading_rad == prev.heading_rad
    assert beliefs[9].heading_rad == pytest.approx(math.pi / 2, abs=1e-3)
    assert np.hypot(*beliefs[-1].velocity) < 0.1
    assert beliefs[-1].heading_rad == pytest.approx(math.pi / 2, abs=1e-3)
    assert sm.predict(50.0).heading_rad == beliefs[-1].heading_rad
    # the fallback was needed: the decaying velocity overshoots, so its own direction is about -pi/2
    raw = [math.atan2(b.velocity[1], b.velocity[0]) for b in beliefs[10:]]
    assert min(raw) < -1.0


def test_importing_the_package_does_not_load_gtsam() -> None:
    code = (
        "import sys, estimator, estimator.smoother, estimator.isam2, estimator.batch, mua_bench.estimator\n"
        "print('gtsam' in sys.modules)"
    )
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("backend", GTSAM_BACKENDS)
def test_gtsam_backends_rebuild_nothing_on_a_second_source(backend: str) -> None:
    """An equal timestamp adds one factor, no value."""
    sm = make_smoother(config(backend))
    sm.update(0.0, [0.0, 0.0])
    sm.update(1.0, [0.1, 0.0])
    before = sm.core.graph_size()  # type: ignore[attr-defined]
    sm.update(1.0, [0.12, 0.01], 0.3)
    after = sm.core.graph_size()  # type: ignore[attr-defined]
    assert after["values"] == before["values"] and after["factors"] == before["factors"] + 1
