"""`mua-nbv demo` (what `make demo` runs): three processes over Zenoh on loopback, one episode with the
default settings, a report folder; every process stopped afterwards, also on Ctrl-C and on failure.
The distributed episode equals the in-process episode of the same seed, to the last digit."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from system_stack import in_process_run, network_log, pids_with_arg, read_run

pytestmark = [pytest.mark.system, pytest.mark.timeout(240)]


def _demo(out: Path, prefix: str, *extra: str) -> list[str]:
    return [sys.executable, "-m", "bridge", "demo", "--out", str(out), "--prefix", prefix, *extra]


def test_demo_writes_the_report_and_matches_the_in_process_episode(tmp_path: Path, prefix: str) -> None:
    out = tmp_path / "demo"
    done = subprocess.run(_demo(out, prefix), capture_output=True, text=True, timeout=150)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "iteration 10/10 done" in done.stdout  # progress was shown
    for name in ("results.json", "completeness.png", "config.toml", "table.md", "network.json"):
        assert (out / name).stat().st_size > 0, name
    assert list(out.glob("reconstruction_*.ply"))
    assert not pids_with_arg(prefix), "the demo left processes behind"

    remote = read_run(out)
    assert len(remote["completeness"]) == 11 and remote["completeness"][-1] > remote["completeness"][0]
    net = network_log(out)
    assert len(net["plans"]) == 10 and not any(p["degraded"] or p["attempts"] > 1 for p in net["plans"])
    local = in_process_run(None, seed=0)
    assert [it.get("chosen_pose") for it in remote["iterations"]] == [
        it.get("chosen_pose") for it in local["iterations"]
    ]
    assert remote["completeness"] == local["completeness"]
    assert remote == local  # every recorded number: beliefs, poses, scores, both completeness curves


def test_demo_stops_every_process_on_ctrl_c(tmp_path: Path, prefix: str) -> None:
    out = tmp_path / "demo"
    # Paced at 3 s per step (30 s of episode), so the interrupt lands mid-episode however fast planning
    # is, and however late a loaded machine lets this reader see the progress line.
    cmd = _demo(out, prefix, "--step-period-s", "3.0")
    # Ctrl-C's default action, whatever this test's launcher did (a background job starts with SIGINT
    # ignored, and a Python started so keeps ignoring it)
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        assert proc.stdout is not None
        deadline = time.monotonic() + 60
        for line in proc.stdout:  # wait until the episode is running
            if "iteration 1/10 done" in line or time.monotonic() > deadline:
                break
        assert proc.poll() is None, "the demo ended before it could be interrupted"
        assert len(pids_with_arg(prefix)) >= 3  # demo + its three services
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert rc == 130
    deadline = time.monotonic() + 10
    while pids_with_arg(prefix) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not pids_with_arg(prefix), "Ctrl-C left processes behind"


def test_demo_fails_cleanly_when_a_service_cannot_start(tmp_path: Path, prefix: str) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[estimator]\nno_such_setting = 1\n")
    out = tmp_path / "demo"
    done = subprocess.run(
        _demo(out, prefix, "--config", str(bad)), capture_output=True, text=True, timeout=90
    )
    assert done.returncode != 0
    assert "no_such_setting" in done.stderr  # the failing service's own one-line reason is shown
    assert not pids_with_arg(prefix)
