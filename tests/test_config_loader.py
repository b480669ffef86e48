"""The strict config loader: defaults in code, files override what differs, bad keys named."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from sim.config import ConfigFileError, from_mapping, load_toml, replace_from_mapping, to_dict


@dataclasses.dataclass(frozen=True)
class Inner:
    n: int = 3
    sigma: float = 0.1
    shape: tuple[float, float] = (1.0, 2.0)
    name: str | None = None


@dataclasses.dataclass(frozen=True)
class Outer:
    inner: Inner = Inner()
    flag: bool = False


def test_defaults_and_overrides() -> None:
    cfg = from_mapping(Outer, {"inner": {"n": 5}, "flag": True})
    assert cfg == Outer(inner=Inner(n=5), flag=True)
    assert replace_from_mapping(cfg, {"inner": {"sigma": 2}}) == Outer(inner=Inner(n=5, sigma=2.0), flag=True)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"inner": {"m": 1}}, "inner.m: unknown key"),
        ({"inner": {"n": "five"}}, "inner.n: expected an integer"),
        ({"inner": {"n": True}}, "inner.n: expected an integer"),
        ({"inner": {"sigma": "x"}}, "inner.sigma: expected a number"),
        ({"inner": {"shape": [1.0]}}, "inner.shape: expected 2 values"),
        ({"flag": 1}, "flag: expected true or false"),
        ({"inner": 3}, "inner: expected a table"),
    ],
)
def test_bad_values_name_the_key(data: dict, message: str) -> None:
    with pytest.raises(ConfigFileError, match=message):
        from_mapping(Outer, data)


def test_toml_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text("flag = true\n[inner]\nn = 7\nshape = [3.0, 4.0]\n", encoding="utf-8")
    cfg = from_mapping(Outer, load_toml(path))
    assert cfg.inner.shape == (3.0, 4.0) and cfg.inner.n == 7 and cfg.flag
    assert to_dict(cfg)["inner"]["shape"] == [3.0, 4.0]


def test_toml_errors_are_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("flag = \n", encoding="utf-8")
    with pytest.raises(ConfigFileError) as exc:
        load_toml(bad)
    assert "\n" not in str(exc.value) and "bad.toml" in str(exc.value)
    with pytest.raises(ConfigFileError, match="no such config file"):
        load_toml(tmp_path / "missing.toml")
