"""The one launcher of every command: strict flags, -v anywhere, known errors in one line, shared config."""

from __future__ import annotations

import dataclasses
import signal
from pathlib import Path

import pytest

from bridge.cli import main, parse_args
from bridge.cli.launcher import KNOWN_TABLES, SIM_TABLES, known_error, load_tables, run_command
from bridge.cli.planner import planner_configs


def test_a_prefix_of_a_flag_is_not_the_flag(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        parse_args(["experiment", "--preset", "smoke", "--seed", "3"])  # --seeds exists; --seed does not
    assert exc.value.code == 2
    assert "unrecognized arguments: --seed 3" in capsys.readouterr().err
    _, args = parse_args(["experiment", "--preset", "smoke", "--seeds", "3"])
    assert args.seeds == 3


def test_verbose_counts_before_and_after_the_command() -> None:
    assert parse_args(["-v", "estimator", "-v"])[1].verbose == 2
    assert parse_args(["planner", "-vv"])[1].verbose == 2
    assert parse_args(["estimator"])[1].verbose == 0


def test_only_the_chosen_command_is_built_in_full() -> None:
    _, args = parse_args(["estimator", "--q-c", "0.02"])
    assert args.q_c == 0.02 and args.command == "estimator"
    with pytest.raises(SystemExit):
        parse_args(["estimator", "--policy", "mc"])  # a planner flag is not the estimator's


def test_planner_policy_choices_come_from_the_registry(capsys: pytest.CaptureFixture[str]) -> None:
    from planner import policy_names

    for name in policy_names():
        assert parse_args(["planner", "--policy", name])[1].policy == name
    with pytest.raises(SystemExit):
        parse_args(["planner", "--policy", "greedy"])
    assert "invalid choice: 'greedy'" in capsys.readouterr().err


def test_a_misspelt_table_stops_a_service_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("[estimatr]\nwindow = 5\n")
    for command in ("estimator", "planner", "sim"):
        assert main([command, "--config", str(cfg)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [
            f"mua-nbv {command}: {cfg}: unknown table [estimatr] (known: {', '.join(KNOWN_TABLES)})"
        ]


def test_shared_tables_of_other_commands_are_accepted(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("[zenoh]\nprefix = 'x'\n[experiment]\nseeds = 2\n[sim]\ntarget = 'duck'\n")
    assert set(load_tables(cfg)) == {"zenoh", "experiment", "sim"}
    assert load_tables(None) == {}


def test_sim_tables_are_the_simulator_config_fields() -> None:
    from sim.settings import SystemConfig

    assert SIM_TABLES == tuple(f.name for f in dataclasses.fields(SystemConfig))


def test_planner_service_config_equals_the_simulators(tmp_path: Path) -> None:
    """Built without the simulator, the planner's map, planner and camera match SystemConfig's."""
    from mua_config import ConfigFileError
    from sim.settings import system_config_from_mapping

    data = {
        "camera": {"width": 160, "height": 120, "fx": 138.6, "fy": 138.6},
        "map": {"resolution": 0.05},
        "planner": {"policy": "mean", "n_samples": 12},
        "planner_node": {"frame_wait_s": 2.0},
    }
    map_cfg, planner_cfg, node_cfg = planner_configs(data)
    system = system_config_from_mapping({k: v for k, v in data.items() if k in SIM_TABLES})
    assert (map_cfg, planner_cfg) == (system.map, system.planner)
    assert planner_cfg.camera.width == 160 and node_cfg.frame_wait_s == 2.0
    assert planner_configs({})[:2] == (
        system_config_from_mapping({}).map,
        system_config_from_mapping({}).planner,
    )
    with pytest.raises(ConfigFileError, match=r"planner\.camera differs from camera"):
        planner_configs({**data, "planner": {"camera": {"width": 640, "height": 480}}})


def test_known_errors_are_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    from bridge.errors import CodecError
    from mua_config import ConfigFileError

    def fail(exc: BaseException) -> object:
        def run(_args: object) -> int:
            raise exc

        return run

    assert run_command("x", fail(ConfigFileError("a.toml: line\n 3")), None) == 2
    assert capsys.readouterr().err == "mua-nbv x: a.toml: line 3\n"
    assert run_command("x", fail(CodecError("bad", "payload")), None) == 2
    assert run_command("x", fail(FileNotFoundError(2, "No such file", "f.csv")), None) == 2
    assert run_command("x", fail(KeyboardInterrupt()), None) == 130
    with pytest.raises(ZeroDivisionError):  # a bug keeps its traceback
        run_command("x", fail(ZeroDivisionError("bug")), None)
    assert not known_error(RuntimeError("bug"))
    before = signal.getsignal(signal.SIGTERM)
    run_command("x", lambda _a: 0, None)
    assert signal.getsignal(signal.SIGTERM) == before  # the launcher's SIGTERM handler is removed again


def test_sigterm_unwinds_a_one_shot_command_like_ctrl_c() -> None:
    import os

    def run(_args: object) -> int:
        os.kill(os.getpid(), signal.SIGTERM)
        raise AssertionError("SIGTERM did not interrupt the command")

    assert run_command("x", run, None) == 130
