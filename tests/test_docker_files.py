"""The container files say what they do: the compose file's endpoints and published ports follow the port
variables, the reports folder is made writable for the simulator's user before it starts, and the image
installs the base dependencies (reports included) of every package. Checked statically (no Docker daemon
in the test environment), with compose's own variable syntax resolved as compose resolves it."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any

from ruamel.yaml import YAML

ROOT = Path(__file__).resolve().parents[1]
_VAR = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(?::-([^${}]*))?\}")


def interpolate(text: str, env: dict[str, str]) -> str:
    """``${VAR}`` / ``${VAR:-default}``, nested defaults included (innermost first, as compose does)."""
    while True:
        new = _VAR.sub(lambda m: env.get(m.group(1)) or (m.group(2) or ""), text)
        if new == text:
            return new
        text = new


def compose(env: dict[str, str]) -> dict[str, Any]:
    raw = (ROOT / "docker" / "compose.yaml").read_text(encoding="utf-8")
    return dict(YAML(typ="safe").load(interpolate(raw, env)))


def test_endpoints_and_published_ports_follow_the_port_variables() -> None:
    c = compose({"MUA_ESTIMATOR_PORT": "7500", "MUA_PLANNER_PORT": "7600"})["services"]
    assert "tcp/0.0.0.0:7500" in c["estimator"]["command"]
    assert c["planner"]["command"][c["planner"]["command"].index("--connect") + 1] == "tcp/estimator:7500"
    sim = c["sim"]["command"]
    connects = [sim[i + 1] for i, a in enumerate(sim) if a == "--connect"]
    assert connects == ["tcp/estimator:7500", "tcp/planner:7600"]
    assert c["estimator"]["ports"] == ["127.0.0.1:7500:7500"] and c["planner"]["ports"] == [
        "127.0.0.1:7600:7600"
    ]
    two_hosts = compose({"MUA_BIND": "0.0.0.0", "MUA_ESTIMATOR_ENDPOINT": "tcp/10.0.0.1:7460"})["services"]
    assert two_hosts["estimator"]["ports"] == ["0.0.0.0:7460:7460"]
    assert "tcp/10.0.0.1:7460" in two_hosts["sim"]["command"]


def test_reports_folder_is_made_writable_before_the_simulator_starts() -> None:
    c = compose({"MUA_UID": "1234", "MUA_GID": "99"})["services"]
    assert c["sim"]["depends_on"]["reports"] == {"condition": "service_completed_successfully"}
    assert c["sim"]["user"] == "1234:99" and "../reports:/reports" in c["sim"]["volumes"]
    init = c["reports"]
    assert init["user"] == "0:0" and "../reports:/reports" in init["volumes"]
    assert "chown 1234:99" in " ".join(init["entrypoint"]) and "mkdir -p /reports/compose" in " ".join(
        init["entrypoint"]
    )
    assert "/reports/compose/session.mcap" in c["sim"]["command"]


def test_image_installs_every_package_with_its_base_dependencies() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    packages = [p.rstrip("*") for p in project["tool"]["setuptools"]["packages"]["find"]["include"]]
    dockerfile = (ROOT / "docker" / "Dockerfile").read_text(encoding="utf-8")
    for pkg in packages:
        assert f"COPY {pkg} ./{pkg}" in dockerfile, pkg
    assert "pip install -c constraints.txt ." in dockerfile  # the base dependencies ...
    base = {re.split(r"[=<>\[ ]", d)[0] for d in project["project"]["dependencies"]}
    assert {"matplotlib", "mcap", "rosbags"} <= base  # ... which include what reports and record need
