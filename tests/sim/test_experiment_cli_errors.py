"""A bad target is refused in one line before any worker starts (not once per failed run)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def test_unknown_object_is_one_line_and_runs_nothing(tmp_path: Path) -> None:
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "bridge",
            "experiment",
            "--preset",
            "smoke",
            "--object",
            "no_such_mesh",
            "--out",
            str(tmp_path / "r"),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2
    lines = [ln for ln in out.stderr.splitlines() if ln.startswith("mua-nbv experiment:")]
    assert len(lines) == 1 and "unknown target 'no_such_mesh'" in lines[0]
    assert not (tmp_path / "r").exists()
