"""Smoke tests of the command line: every subcommand answers --help, in a real subprocess."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from bridge.cli import COMMANDS, build_parser

pytestmark = pytest.mark.system  # every test here runs the command line in a child process


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "bridge", *args], capture_output=True, text=True, timeout=120
    )


def test_top_level_help_lists_every_command() -> None:
    out = _cli("--help")
    assert out.returncode == 0, out.stderr
    for name in COMMANDS:
        assert name in out.stdout


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_each_command_has_help(command: str) -> None:
    out = _cli(command, "--help")
    assert out.returncode == 0, out.stderr
    assert "usage: mua-nbv " + command in out.stdout


def test_no_command_prints_help_and_fails() -> None:
    out = _cli()
    assert out.returncode == 2
    assert "usage: mua-nbv" in out.stdout


def test_every_registered_command_is_present() -> None:
    """A module missing from bridge/cli must not silently drop its command."""
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert set(sub.choices) == set(COMMANDS)  # type: ignore[arg-type]


def test_bench_rejects_unknown_target() -> None:
    out = _cli("bench", "nonsense")
    assert out.returncode == 2
    assert "invalid choice" in out.stderr


def test_bench_kill_every_is_for_the_soak_only_and_bounded() -> None:
    for args in (("estimator", "--kill-every", "1"), ("soak", "--kill-every", "0")):
        out = _cli("bench", *args)
        assert out.returncode == 2 and "--kill-every needs the soak target" in out.stderr, out.stderr


def test_experiment_help_lists_every_preset_and_method() -> None:
    from sim.experiments import METHOD_NAMES
    from sim.presets import PRESETS

    out = _cli("experiment", "--help")
    assert out.returncode == 0, out.stderr
    text = " ".join(re.sub(r"-\s*\n\s*", "-", out.stdout).split())  # argparse wraps at hyphens
    for name in (*PRESETS, *METHOD_NAMES):
        assert name in text, name
