"""The command line's conventions: ``--version``; each flag's default said once in its help; a unit in
the help of every flag named in seconds; the units of q_c and σ said under every table that shows them."""

from __future__ import annotations

import argparse
import re
import subprocess
import sys

import pytest

from bridge.cli import HelpFormatter, build_parser, version

pytestmark = pytest.mark.math


def _actions() -> list[tuple[str, argparse.Action]]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return [(name, a) for name, p in sub.choices.items() for a in p._actions]


def test_version_is_the_installed_packages() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "bridge", "--version"], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0 and done.stdout.strip() == f"mua-nbv {version()}"
    assert (version() != "" and re.match(r"^\d+\.\d+", version())) or version() == "unknown"


def test_every_default_is_said_once() -> None:
    formatter = HelpFormatter("mua-nbv")
    for command, action in _actions():
        text = formatter._expand_help(action) if action.help else ""
        assert len(re.findall(r"\(default|; default", text)) <= 1, (
            command,
            action.option_strings,
            text,
        )


def test_the_certs_days_default_is_said_once_in_the_rendered_help() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "bridge", "certs", "--help"], capture_output=True, text=True, timeout=60
    )
    text = " ".join(done.stdout.split())
    assert "(default: 365)" in text and "(default 365)" not in text


def test_flags_in_seconds_say_so() -> None:
    for command, action in _actions():
        names = [
            o
            for o in action.option_strings
            if o.endswith("-s") or o in ("--wait-connect", "--wait-subscriber")
        ]
        if names:
            text = action.help or ""
            assert re.search(r"\(s\b|\(s;|\bs\)|seconds|\bS s\b", text), (command, names, text)


def test_tables_with_q_c_say_its_unit() -> None:
    import json
    from pathlib import Path

    from sim.report import UNITS_NOTE, table_document

    doc = json.loads(
        (Path(__file__).parents[1] / "results" / "paper-process-noise" / "results.json").read_text()
    )
    runs = doc["runs"][:6]
    assert any("q_c" in r["setting"] for r in runs)
    assert UNITS_NOTE in table_document(runs, experiment=doc["experiment"]) and "m²/s³" in UNITS_NOTE
    no_q_c = [dict(r, setting="default") for r in runs]
    assert UNITS_NOTE not in table_document(no_q_c, experiment=doc["experiment"])
