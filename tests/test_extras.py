"""A missing optional extra ends every command that needs it with one line and the install hint, before
any work starts (no traceback, exit code 2, said once). The extra is blocked in a fresh interpreter by
setting its modules to None in ``sys.modules`` (an import of them then fails as if not installed)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from mua_config.extras import EXTRAS, MissingExtraError, install_hint, missing_modules, require_extra

ROOT = Path(__file__).resolve().parents[1]


def run_blocked(blocked: tuple[str, ...], argv: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    code = (
        "import sys\n"
        f"for name in {list(blocked)!r}: sys.modules[name] = None\n"
        "from bridge.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    return subprocess.run(
        [sys.executable, "-c", code, *argv], cwd=cwd, capture_output=True, text=True, timeout=120
    )


@pytest.mark.system
@pytest.mark.parametrize(
    ("blocked", "argv", "expected"),
    [
        (("rerun",), ["demo", "--viewer", "save", "v.rrd", "--out", "r"], "mua-nbv demo: --viewer save"),
        (("rerun",), ["sim", "--viewer", "connect", "rerun+http://127.0.0.1:9/proxy"], "mua-nbv sim:"),
        (("rerun",), ["planner", "--viewer", "spawn"], "mua-nbv planner: --viewer spawn"),
        (
            ("distributed",),
            ["experiment", "--preset", "smoke", "--executor", "dask", "--out", "r"],
            "mua-nbv experiment: executor",
        ),
        (("distributed",), ["bench", "experiment", "--quick"], "mua-nbv bench: bench experiment"),
    ],
)
def test_missing_extra_is_one_line_with_the_hint_before_any_work(
    tmp_path: Path, blocked: tuple[str, ...], argv: list[str], expected: str
) -> None:
    proc = run_blocked(blocked, argv, tmp_path)
    extra = "viewer" if blocked == ("rerun",) else "dask"
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and len(lines) == 1, proc.stderr
    assert lines[0].startswith(expected) and lines[0].endswith(install_hint(extra)), lines
    assert "-e ." not in proc.stderr
    assert list(tmp_path.iterdir()) == []  # nothing written: no report folder, no recording


@pytest.mark.math
def test_require_extra_names_the_missing_module_and_the_installed_package_hint(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setitem(sys.modules, "rerun", None)
    assert missing_modules("viewer") == ["rerun"]
    with pytest.raises(MissingExtraError) as exc:
        require_extra("viewer", "--viewer save")
    assert str(exc.value) == (
        "--viewer save needs the viewer extra (no module rerun): pip install 'mua-nbv[viewer]'"
    )
    with pytest.raises(KeyError):
        missing_modules("viewr")


@pytest.mark.math
def test_the_extras_table_follows_pyproject() -> None:
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    declared = set(project["optional-dependencies"])
    assert set(EXTRAS) - {"ros"} <= declared  # ros: the native node's rclpy comes from a ROS 2 install


@pytest.mark.math
def test_bench_says_once_up_front_which_comparisons_a_missing_bench_extra_drops(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from bridge.cli.bench import _check_extras

    monkeypatch.setitem(sys.modules, "octomap", None)
    _check_extras(["estimator", "mapping"])
    assert capsys.readouterr().err.splitlines() == [
        "bench mapping: comparison rows skipped without the bench extra: pip install 'mua-nbv[bench]'"
    ]
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(MissingExtraError, match=r"^bench experiment needs the dask extra"):
        _check_extras(["estimator", "experiment"])


@pytest.mark.math
def test_no_hint_anywhere_uses_an_editable_install() -> None:
    for path in [*ROOT.glob("*/bench*.py"), *ROOT.glob("bridge/**/*.py"), *ROOT.glob("sim/*.py")]:
        assert "pip install -e" not in path.read_text(encoding="utf-8"), path
