"""The in-process estimator port applies the estimator service's measurement checks (``Track``): a
refused fix is counted by reason and leaves the belief as it was; accepted fixes give exactly the
smoother's beliefs."""

from __future__ import annotations

import numpy as np

from estimator import SmootherConfig, make_smoother
from sim.local import LocalEstimator


def test_the_in_process_port_gates_outliers_and_counts_them() -> None:
    port = LocalEstimator(SmootherConfig())
    port.start_episode("ep")
    direct = make_smoother(SmootherConfig())
    for k in range(5):
        xy = np.array([0.1 * k, 0.0])
        got, want = port.update(0.5 * k, xy), direct.update(0.5 * k, xy)
        assert got.t == want.t and got.mean.tolist() == want.mean.tolist()
        assert got.cov.tolist() == want.cov.tolist()
    before = port.belief_at(2.0)
    after = port.update(2.5, np.array([1e3, 0.0]))  # far outside the chi-square gate
    assert port.rejected == {"outlier": 1}
    assert after.t == 2.0 and after.mean.tolist() == before.mean.tolist()
    assert port.update(2.5, np.array([float("nan"), 0.0])).t == 2.0  # malformed: refused, counted
    assert port.rejected == {"outlier": 1, "invalid_measurement": 1}
    port.start_episode("ep2")
    assert port.rejected == {}
