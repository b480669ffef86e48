"""Outages of the estimator during a 100 Hz replay, with real processes on loopback.

- SIGSTOP for 3 s (three times the 1 s lease, so the link drops): every fix is still accepted, none is
  missed, and the final belief equals, bit for bit, a direct smoother fed the whole file;
- kill -9 and an immediate restart on the same endpoint, the machine loaded and the restarted estimator
  slowed: it fetches the replay's cache by sequence number whether it finds the source before or after
  it subscribes, receives every fix once, and its final belief equals a direct smoother's (1e-9).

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
N_ROWS = 2000  # 20 s: an outage early in it leaves the replay 15 s to run on, plus its 10 s wait for acks


def _write_track(path: Path, seed: int = 0, rows: int = N_ROWS) -> None:
    """A target at 0.5 m/s sampled at 100 Hz, noise bounded well inside the gate."""
    rng = np.random.default_rng(seed)
    noise = np.clip(rng.normal(0.0, 0.05, (rows, 2)), -0.1, 0.1)
    lines = ["t,x,y,sigma"]
    for k in range(rows):
        t = k / RATE_HZ
        x, y = float(0.5 * t + noise[k, 0]), float(0.2 * np.sin(0.3 * t) + noise[k, 1])
        lines.append(f"{t!r},{x!r},{y!r},0.1")
    path.write_text("\n".join(lines) + "\n")


def _direct_belief(path: Path, n_rows: int = N_ROWS) -> Any:
    rows, skipped = read_rows(path)
    assert not skipped and len(rows) == n_rows
    s = make_smoother(SmootherConfig())
    for r in rows:
        b = s.update(r.t, np.array([r.x, r.y]), sigma=r.sigma)
    return b


def _start_replay(services: Any, csv: Path, endpoint: str, *extra: str) -> subprocess.Popen[str]:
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
        *extra,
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
    services: Any, probe_factory: Any, tmp_path: Path, slow: Any
) -> None:
    """What drops the link is the frozen process itself (3 s, three leases), not the machine's load: no
    CPU hog here (the kill -9 cases below run with one, where the load decides the discovery order)."""
    csv = tmp_path / "track.csv"
    _write_track(csv)
    est = services.start_service("estimator", "estimator", "--node-id", "e0", "--status-period", "0.5")
    probe = probe_factory([est.endpoints[0]])
    replay = _start_replay(services, csv, est.endpoints[0])
    try:
        _drone_counts(probe, lambda c, s: c.get("received", 0) >= 500, timeout_s=60.0)
        slow(est.pid, stop_s=3.0, run_s=0.0, bursts=1).join()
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


@pytest.mark.parametrize("discovered", ["before", "after"])
def test_kill9_and_restart_rebuilds_the_track_from_the_cache(
    services: Any, probe_factory: Any, tmp_path: Path, cpu_hog: Any, slow: Any, discovered: str
) -> None:
    """kill -9 of the estimator at 100 Hz on a loaded machine (a busy process on every core); the
    restarted one finds the source before it subscribes (it waits for its peers) or only after (the
    source is stopped until the new estimator is up, which then subscribes at once), and is itself
    slowed by SIGSTOP bursts while it recovers. Either way it receives every fix of the file once, from
    the source's cache and then live, and its final belief is a smoother's fed the whole file."""
    csv = tmp_path / "track.csv"
    _write_track(csv, seed=1)
    args = ("estimator", "--node-id", "e0", "--status-period", "0.5", "--queue-size", "4000")
    est = services.start_service("estimator", *args, "--peer-wait", "0")
    endpoint = est.endpoints[0]
    probe = probe_factory([endpoint])
    replay = _start_replay(services, csv, endpoint, "--cache-s", "60")  # the whole 20 s file
    try:
        _drone_counts(probe, lambda c, s: c.get("received", 0) >= 500, timeout_s=60.0)
        if discovered == "after":
            os.kill(replay.pid, signal.SIGSTOP)
        est.kill9()
        services.procs.remove(est)
        wait = "0" if discovered == "after" else "5"
        est = services.start_service("estimator", *args, "--peer-wait", wait, listen=endpoint)
        if discovered == "after":  # subscribed (its token is up) before the source can find it
            os.kill(replay.pid, signal.SIGCONT)
        slow(est.pid, stop_s=0.3, run_s=0.3, bursts=5)
        out, _ = replay.communicate(timeout=120)
    finally:
        if replay.poll() is None:
            os.kill(replay.pid, signal.SIGCONT)
            replay.kill()
    assert replay.returncode == 0, out
    done = _drone_counts(probe, lambda c, s: c.get("received", 0) >= N_ROWS and s["queued"] == 0, 60.0)
    counts, totals = done["per_target"]["drone"], done["counters"]
    assert counts["received"] == N_ROWS and counts["accepted"] == N_ROWS, (counts, totals)
    assert totals.get("rejected", 0) == 0 and totals.get("missed", 0) == 0, totals  # none twice, none lost
    assert totals.get("dropped_oldest", 0) == 0 and totals["targets_created"] == 1, totals
    got, expect = _latest_belief(probe), _direct_belief(csv)
    assert got.t == expect.t, (got.t, expect.t)
    np.testing.assert_allclose(got.mean, expect.mean, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.cov, expect.cov, rtol=0, atol=1e-9)


def test_an_outage_longer_than_the_cache_continues_the_track_from_its_checkpoint(
    services: Any, probe_factory: Any, tmp_path: Path
) -> None:
    """kill -9, then 11 s down (the replay caches 10 s): with ``--state-dir`` the restarted estimator
    rebuilds the track from its checkpoint (not created anew), the fixes it already had that the cache
    sends again are refused as duplicates, and what neither the checkpoint nor the cache held is counted
    missed; the track ends where the file ends, within 3 sigma of a smoother fed the whole file."""
    csv = tmp_path / "track.csv"
    rows = 2500  # killed ~6 s in, 11 s down: the replay still runs 8 s after the restart, then waits for acks
    _write_track(csv, seed=2, rows=rows)
    state = tmp_path / "state"
    args = ("estimator", "--node-id", "e0", "--status-period", "0.5", "--queue-size", "4000")
    est = services.start_service("estimator", *args, "--state-dir", str(state), "--peer-wait", "0")
    endpoint = est.endpoints[0]
    probe = probe_factory([endpoint])
    replay = _start_replay(services, csv, endpoint)
    try:
        _drone_counts(probe, lambda c, s: c.get("received", 0) >= 600, timeout_s=60.0)
        deadline = time.monotonic() + 20.0
        while not (state / "tracks.ckpt").exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert (state / "tracks.ckpt").exists()
        est.kill9()
        services.procs.remove(est)
        time.sleep(11.0)
        services.start_service("estimator", *args, "--state-dir", str(state), listen=endpoint)
        out, _ = replay.communicate(timeout=120)
    finally:
        if replay.poll() is None:
            replay.kill()
    assert replay.returncode == 0, out
    done = _drone_counts(probe, lambda c, s: s["queued"] == 0 and c.get("received", 0) >= 600, 60.0)
    totals = done["counters"]
    assert totals["checkpoint.restored"] == 1 and totals.get("targets_created", 0) == 0, totals
    assert totals.get("missed", 0) > 0, totals  # fixes neither the checkpoint nor the 10 s cache held
    assert totals.get("rejected", 0) == totals.get("rejected.duplicate", 0), totals
    got, expect = _latest_belief(probe), _direct_belief(csv, rows)
    assert got.t == expect.t, (got.t, expect.t)
    err = got.mean[:2] - expect.mean[:2]
    sigma = float(np.sqrt(np.max(np.linalg.eigvalsh(got.cov[:2, :2]))))
    assert np.all(np.abs(err) <= 3.0 * sigma), (err, sigma)
