"""Outages of the estimator during a 100 Hz replay, with real processes on loopback.

- SIGSTOP for 3 s (three times the 1 s lease, so the link drops): every fix is still accepted, none is
  missed, and the final belief equals, bit for bit, a direct smoother fed the whole file;
- kill -9 and an immediate restart on the same endpoint: the restarted estimator rebuilds the track from
  the replay's cache (history), and its final belief is within 3 sigma of the no-fault one.

The replay reports what the estimator received and accepted (its status counters), not only what it sent.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bridge.tools.procs import bridge_command
from bridge.tools.replay import read_rows
from bridge.wire import codecs
from estimator import SmootherConfig, make_smoother

pytestmark = [pytest.mark.system, pytest.mark.timeout(180)]

RATE_HZ = 100.0
N_ROWS = 3000  # 30 s


def _write_track(path: Path, seed: int = 0) -> None:
    """A target at 0.5 m/s sampled at 100 Hz, noise bounded well inside the gate."""
    rng = np.random.default_rng(seed)
    noise = np.clip(rng.normal(0.0, 0.05, (N_ROWS, 2)), -0.1, 0.1)
    lines = ["t,x,y,sigma"]
    for k in range(N_ROWS):
        t = k / RATE_HZ
        x, y = float(0.5 * t + noise[k, 0]), float(0.2 * np.sin(0.3 * t) + noise[k, 1])
        lines.append(f"{t!r},{x!r},{y!r},0.1")
    path.write_text("\n".join(lines) + "\n")


def _direct_belief(path: Path) -> Any:
    rows, skipped = read_rows(path)
    assert not skipped and len(rows) == N_ROWS
    s = make_smoother(SmootherConfig())
    for r in rows:
        b = s.update(r.t, np.array([r.x, r.y]), sigma=r.sigma)
    return b


def _start_replay(services: Any, csv: Path, endpoint: str) -> subprocess.Popen[str]:
    argv = bridge_command(
        "replay",
        str(csv),
        "--target-id",
        "drone",
        "--rate",
        "realtime",
        "--connect",
        endpoint,
        "--prefix",
        services.prefix,
        "--wait-subscriber",
        "10",
    )
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _drone_counts(probe: Any, until: Any, timeout_s: float = 30.0) -> dict[str, Any]:
    status = probe.status(
        "estimator",
        "e0",
        timeout_s=timeout_s,
        until=lambda s: "drone" in s.get("per_target", {}) and until(s["per_target"]["drone"], s),
    )
    return status  # type: ignore[no-any-return]


def _latest_belief(probe: Any) -> Any:
    replies = list(probe.session.get(probe.keys.belief_at("drone"), timeout=5.0))
    assert replies and replies[0].ok is not None, replies
    return codecs.decode_belief_single(replies[0].ok.payload.to_bytes())


def test_sigstop_3s_during_a_100hz_replay_loses_nothing(
    services: Any, probe_factory: Any, tmp_path: Path
) -> None:
    csv = tmp_path / "track.csv"
    _write_track(csv)
    est = services.start_service("estimator", "estimator", "--node-id", "e0", "--status-period", "0.5")
    probe = probe_factory([est.endpoints[0]])
    replay = _start_replay(services, csv, est.endpoints[0])
    try:
        _drone_counts(probe, lambda c, s: c.get("received", 0) >= 800)
        os.kill(est.pid, signal.SIGSTOP)
        time.sleep(3.0)
        os.kill(est.pid, signal.SIGCONT)
        out, _ = replay.communicate(timeout=90)
    finally:
        if replay.poll() is None:
            replay.kill()
    assert replay.returncode == 0, out
    done = _drone_counts(probe, lambda c, s: c.get("received", 0) >= N_ROWS)
    counts, totals = done["per_target"]["drone"], done["counters"]
    assert counts["received"] == N_ROWS and counts["accepted"] == N_ROWS, counts
    assert totals.get("missed", 0) == 0 and totals.get("missed_transport", 0) == 0, totals
    assert totals.get("rejected", 0) == 0 and totals.get("dropped_oldest", 0) == 0, totals
    assert f"published {N_ROWS} of {N_ROWS}" in out and f"accepted {N_ROWS}, rejected 0" in out, out
    got, expect = _latest_belief(probe), _direct_belief(csv)
    assert got.t == expect.t and np.array_equal(got.mean, expect.mean) and np.array_equal(got.cov, expect.cov)


def test_kill9_and_restart_rebuilds_the_track_from_the_cache(
    services: Any, probe_factory: Any, tmp_path: Path
) -> None:
    csv = tmp_path / "track.csv"
    _write_track(csv, seed=1)
    args = ("estimator", "--node-id", "e0", "--status-period", "0.5", "--queue-size", "4000")
    est = services.start_service("estimator", *args)
    endpoint = est.endpoints[0]
    probe = probe_factory([endpoint])
    replay = _start_replay(services, csv, endpoint)
    try:
        killed_at = _drone_counts(probe, lambda c, s: c.get("received", 0) >= 1500)  # past the 10 s cache
        est.kill9()
        services.procs.remove(est)
        services.start_service("estimator", *args, listen=endpoint)
        rebuilt = _drone_counts(probe, lambda c, s: c.get("accepted", 0) >= 1000, timeout_s=20.0)
        assert rebuilt["counters"]["targets_created"] == 1
        out, _ = replay.communicate(timeout=90)
    finally:
        if replay.poll() is None:
            replay.kill()
    assert replay.returncode == 0, out
    k = killed_at["per_target"]["drone"]["received"]
    done = _drone_counts(probe, lambda c, s: c.get("received", 0) >= N_ROWS - k and s["queued"] == 0)
    counts = done["per_target"]["drone"]
    # The restarted estimator got the cache (1000 fixes = the last 10 s before it came back, its downtime
    # included), then the rest; without the cache it would have only the ~N_ROWS - k - 150 fixes after.
    got_n = counts["received"]
    assert 1000 + (N_ROWS - k) - 300 <= got_n <= 1000 + (N_ROWS - k), (counts, k)
    assert counts["accepted"] == got_n and done["counters"].get("missed", 0) == 0, done
    assert "estimator e0: received" in out, out
    got, expect = _latest_belief(probe), _direct_belief(csv)
    assert got.t == expect.t
    err = got.mean[:2] - expect.mean[:2]
    sigma = float(np.sqrt(np.max(np.linalg.eigvalsh(expect.cov[:2, :2]))))
    assert np.all(np.abs(err) <= 3.0 * sigma), (err, sigma)
