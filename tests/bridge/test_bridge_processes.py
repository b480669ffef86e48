"""``mua-nbv estimator`` and ``mua-nbv replay`` as real processes (spawned, never forked), on loopback."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bridge_helpers import BeliefStream, position_publisher, put_position
from bridge_nodes import start_node
from bridge_strategies import same_bits

from bridge.net.session import ZenohSettings, listening, open_session
from bridge.tools.replay import parse_lines, read_rows, replay
from bridge.wire.codecs import PositionMsg
from bridge.wire.keys import Keys
from estimator import SmootherConfig, make_smoother

KEYS = Keys()
ROOT = Path(__file__).resolve().parents[2]


def _spawn(*args: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "bridge", *args],
        cwd=ROOT,
        env=env,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


def _wait_alive(session: Any, node_id: str, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if list(session.liveliness().get(KEYS.alive("estimator", node_id), timeout=1.0)):
            return
        time.sleep(0.1)
    raise AssertionError("estimator process never declared its liveliness token")


@pytest.mark.system  # runs the command line in a child process
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_estimator_process_serves_and_shuts_down_cleanly(endpoint: str, sig: signal.Signals) -> None:
    proc = _spawn(
        "estimator", "--listen", endpoint, "--node-id", "proc", "--backend", "batch", "--q-c", "0.015"
    )
    try:
        with open_session(ZenohSettings(connect=(endpoint,))) as session:
            _wait_alive(session, "proc")
            beliefs = BeliefStream(session, KEYS)
            pub = position_publisher(session, KEYS, "p")
            direct = make_smoother(SmootherConfig(backend="batch", q_c=0.015))
            for k in range(4):
                msg = PositionMsg(t=float(k), x=0.5 * k, y=0.0)
                put_position(pub, msg)
                got = beliefs.next(timeout=10)
                want = direct.update(msg.t, np.array([msg.x, msg.y]))
                assert got.backend == "batch" and same_bits(got.current.mean, want.mean)
                assert same_bits(got.current.cov, want.cov)  # same bits across processes, too
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=15)
        assert proc.returncode == 0, err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


@pytest.mark.system  # runs the command line in a child process
def test_estimator_cli_rejects_bad_config_in_one_line(tmp_path: Path) -> None:
    cfg = tmp_path / "e.toml"
    cfg.write_text("[estimator]\nq_c = 0.01\nwindoww = 5\n")
    out = subprocess.run(
        [sys.executable, "-m", "bridge", "estimator", "--config", str(cfg)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2
    assert "estimator.windoww: unknown key" in out.stderr and out.stderr.count("\n") == 1


def test_estimator_cli_config_precedence(tmp_path: Path) -> None:
    import argparse

    from bridge.cli.estimator import add_arguments, smoother_config_from_args

    cfg = tmp_path / "e.toml"
    cfg.write_text('[estimator]\nbackend = "kalman"\nq_c = 0.005\nwindow = 5\n[planner]\nanything = 1\n')
    p = argparse.ArgumentParser()
    add_arguments(p)
    got = smoother_config_from_args(p.parse_args(["--config", str(cfg), "--q-c", "0.015"]))
    assert (got.backend, got.q_c, got.window, got.meas_sigma) == ("kalman", 0.015, 5, 0.10)
    assert smoother_config_from_args(p.parse_args([])) == SmootherConfig()


def test_estimator_node_settings_table_then_flags_and_help_from_the_dataclass(tmp_path: Path) -> None:
    import argparse

    from bridge.cli.estimator import add_arguments, node_config_from_args
    from bridge.nodes.estimator_settings import EstimatorNodeConfig, flag_fields
    from mua_config import ConfigFileError

    cfg = tmp_path / "e.toml"
    cfg.write_text("[estimator_node]\ncoalesce_max = 8\ngate_p = 0.99\nmax_predict_s = 60.0\n")
    p = argparse.ArgumentParser()
    add_arguments(p)
    assert node_config_from_args(p.parse_args([])) == EstimatorNodeConfig()
    got = node_config_from_args(p.parse_args(["--config", str(cfg), "--coalesce", "2", "--gate-p", "off"]))
    assert (got.coalesce_max, got.gate_p, got.max_predict_s) == (2, None, 60.0)
    assert got.peer_wait_s == EstimatorNodeConfig().peer_wait_s
    text = p.format_help()
    for f in flag_fields():  # each flag's help carries the dataclass's default, once
        assert f.metadata["flag"] in text
    assert "(default: 64)" in " ".join(text.split()) and "(default: 0.9999)" in " ".join(text.split())
    cfg.write_text("[estimator_node]\ncoalesce = 8\n")
    with pytest.raises(ConfigFileError, match=r"estimator_node\.coalesce: unknown key"):
        node_config_from_args(p.parse_args(["--config", str(cfg)]))


def test_csv_parsing_skips_and_explains_malformed_lines() -> None:
    text = [
        "# a drone log",
        "t, x, y, sigma",
        "0, 0, 0, 0.1",
        "1, 0.5",
        "2, abc, 1, 0.1",
        "3, 1, inf, 0.1",
        "4, 1, 1, -0.1",
        "-1, 1, 1, 0.1",
        "",
        "5, 2.5, 0.0, 0.2  # trailing comment",
        "6,3,0,0.1,9",
    ]
    rows, skipped = parse_lines(text)
    assert [(r.line, r.t, r.sigma) for r in rows] == [(3, 0.0, 0.1), (10, 5.0, 0.2)]
    reasons = {s.line: s.reason for s in skipped}
    assert set(reasons) == {4, 5, 6, 7, 8, 11}
    assert "expected 4 fields" in reasons[4] and "not a number" in reasons[5] and "not finite" in reasons[6]
    assert "positive" in reasons[7] and "back in time" in reasons[8]
    rows2, skipped2 = parse_lines(["y,t,x", "1,2,3"])  # a header may reorder the columns
    assert (rows2[0].t, rows2[0].x, rows2[0].y, skipped2) == (2.0, 3.0, 1.0, [])


def test_replay_feeds_the_estimator_every_row(endpoint: str, tmp_path: Path) -> None:
    f = tmp_path / "track.csv"
    f.write_text("".join(f"{0.2 * k!r},{0.1 * k!r},{-0.05 * k!r}\n" for k in range(40)) + "oops\n")
    rows, skipped = read_rows(f)
    assert len(rows) == 40 and len(skipped) == 1
    running = start_node(endpoint)
    try:
        with open_session(ZenohSettings(connect=(endpoint,))) as session:
            beliefs = BeliefStream(session, KEYS)
            t0 = time.monotonic()
            stats = replay(session, KEYS, "rp", rows, rate=4.0)  # 7.8 s of source time at 4x
            wall = time.monotonic() - t0
            direct = make_smoother(SmootherConfig())
            for row in rows:
                got = beliefs.next()
                assert same_bits(got.current.mean, direct.update(row.t, np.array([row.x, row.y])).mean)
            assert stats.published == 40
            # ... and it says what the estimator made of them (its status counters for the target)
            assert [(a.received, a.accepted, a.rejected) for a in stats.estimators] == [(40, 40, {})]
            assert wall >= 7.8 / 4.0 - 0.05  # paced: never faster than the source at 4x (a lower bound only)
    finally:
        running.stop()


@pytest.mark.system  # runs the command line in a child process
def test_replay_cli_fast_cdr(endpoint: str, tmp_path: Path) -> None:
    f = tmp_path / "track.csv"
    f.write_text("t,x,y\n" + "".join(f"{k}.0,{k}.5,0.25\n" for k in range(10)) + "1,2\n")
    running = start_node(endpoint)
    try:
        with open_session(ZenohSettings(connect=(endpoint,))) as session:
            beliefs = BeliefStream(session, KEYS)
            out = subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "bridge",
                    "replay",
                    str(f),
                    "--target-id",
                    "cli",
                    "--rate",
                    "fast",
                    "--cdr",
                    "--connect",
                    endpoint,
                ],
                cwd=ROOT,
                capture_output=True,
                text=True,
                timeout=60,
            )
            assert out.returncode == 0, out.stderr
            assert "published 10 of 10 rows" in out.stderr and "skipped 1 malformed" in out.stderr
            assert "line 12: expected 3 fields, got 2" in out.stderr
            assert "estimator test: received 10, accepted 10, rejected 0" in out.stderr, out.stderr
            got = [beliefs.next() for _ in range(10)]
            assert [g.current.t for g in got] == [float(k) for k in range(10)]
    finally:
        running.stop()


def test_bench_quick_returns_rows_for_every_stage() -> None:
    from mua_bench.bridge import STAGES, run

    result = run(quick=True)
    assert result["name"] == "bridge" and len(result["rows"]) == len(STAGES)
    for row in result["rows"]:
        assert row["n"] == 20 and 0 < row["p50_ms"] <= row["p99_ms"] <= row["max_ms"]
    assert any("shared memory off" in note for note in result["notes"])


@pytest.mark.system  # runs the command line in a child process
def test_estimator_cli_reports_a_busy_endpoint_in_one_line() -> None:
    with open_session(ZenohSettings(listen=("tcp/127.0.0.1:0",))) as holder:
        (endpoint,) = listening(holder)  # a TCP port held by this session
        out = subprocess.run(
            [sys.executable, "-m", "bridge", "estimator", "--listen", endpoint],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )
    errors = [ln for ln in out.stderr.splitlines() if ln.startswith("mua-nbv estimator:")]
    assert out.returncode == 2 and len(errors) == 1, out.stderr
    assert "cannot open a zenoh peer session" in out.stderr and "Address already in use" in out.stderr
    assert "Traceback" not in out.stderr
