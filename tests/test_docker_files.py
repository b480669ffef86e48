"""The container files say what they do: the compose file's endpoints and published ports follow the port
variables, the reports folder is made writable for the simulator's user before it starts, and the image
installs the base dependencies (reports included) of every package. Checked statically (no Docker daemon
in the test environment), with compose's own variable syntax resolved as compose resolves it; the
Dockerfile is read instruction by instruction (continuation lines joined)."""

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


def compose(env: dict[str, str], name: str = "compose.yaml") -> dict[str, Any]:
    raw = (ROOT / "docker" / name).read_text(encoding="utf-8")
    return dict(YAML(typ="safe").load(interpolate(raw, env)))


def dockerfile() -> list[tuple[str, str]]:
    """``(INSTRUCTION, arguments)`` of docker/Dockerfile in order (comments dropped, ``\\`` lines joined)."""
    out: list[tuple[str, str]] = []
    pending = ""
    for line in (ROOT / "docker" / "Dockerfile").read_text(encoding="utf-8").splitlines():
        if line.strip().startswith("#") or not line.strip():
            continue
        pending += line.rstrip().removesuffix("\\") + " "
        if not line.rstrip().endswith("\\"):
            word, _, rest = pending.strip().partition(" ")
            out.append((word.upper(), " ".join(rest.split())))
            pending = ""
    return out


def _args(instruction: str) -> list[str]:
    return [a for w, a in dockerfile() if w == instruction]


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
    script = init["entrypoint"][-1]
    assert init["entrypoint"][:2] == ["sh", "-c"] and "mkdir -p /reports/compose" in script
    # only the stack's own folder changes owner: never the host's whole reports/ (no -R, no /reports);
    # /state is the planner's named volume (its checkpoints), not a host folder
    assert re.findall(r"chown\s+(\S+)\s+(.+)$", script) == [("1234:99", "/reports/compose /state")]
    assert "/reports/compose/session.mcap" in c["sim"]["command"]
    assert all(c[name]["user"] == "1234:99" for name in ("estimator", "planner", "sim"))


def test_image_installs_every_package_with_its_base_dependencies() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    packages = [p.rstrip("*") for p in project["tool"]["setuptools"]["packages"]["find"]["include"]]
    dockerfile = (ROOT / "docker" / "Dockerfile").read_text(encoding="utf-8")
    for pkg in packages:
        assert f"COPY {pkg} ./{pkg}" in dockerfile, pkg
    assert 'pip install -c constraints.txt ".[${EXTRAS}]"' in dockerfile  # the base dependencies ...
    base = {re.split(r"[=<>\[ ]", d)[0] for d in project["project"]["dependencies"]}
    assert {"matplotlib", "mcap", "rosbags"} <= base  # ... which include what reports and record need


def test_image_has_the_dask_extra_configs_and_precompiled_kernels_for_any_user() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    assert (
        "ARG EXTRAS=dask" in [f"ARG {a}" for a in _args("ARG")] and "dask" in project["optional-dependencies"]
    )
    assert "configs ./configs" in _args("COPY") and "examples ./examples" in _args("COPY")
    env = " ".join(_args("ENV"))
    assert "NUMBA_CACHE_DIR=/opt/mua-nbv/numba-cache" in env
    (install,) = [a for a in _args("RUN") if "pip install" in a]
    steps = [step.strip() for step in install.split("&&")]
    i_pip, i_warm = (
        steps.index('pip install -c constraints.txt ".[${EXTRAS}]"'),
        steps.index("mua-nbv warmup"),
    )
    i_chmod = steps.index('chmod -R a+rwX "$NUMBA_CACHE_DIR"')
    assert i_pip < i_warm < i_chmod  # compiled after the install, then open to any uid (compose's MUA_UID)
    order = [w for w, _ in dockerfile()]
    assert order.index("ENV") < order.index("RUN", order.index("ARG"))  # the cache dir is set for warmup
    assert order.index("USER") > order.index("RUN", order.index("ARG"))


def test_the_viewer_comment_is_true_and_the_context_leaves_the_venv_out() -> None:
    text = (ROOT / "docker" / "Dockerfile").read_text(encoding="utf-8")
    assert "needs no local viewer" not in text and "viewer" not in " ".join(_args("ARG"))
    assert "missing-extra error" in text and "EXTRAS=dask,viewer" in text
    ignored = {ln.strip() for ln in (ROOT / ".dockerignore").read_text().splitlines() if ln.strip()}
    assert {".venv", ".git", "reports", "results", "**/__pycache__"} <= ignored
    for needed in ("pyproject.toml", "constraints.txt", "README.md", "configs", "examples", "bridge"):
        assert needed not in ignored


def test_services_are_healthy_once_ready_and_the_simulator_waits_for_that() -> None:
    c = compose({})
    for name in ("estimator", "planner"):
        svc = c["services"][name]
        cmd = svc["command"]
        assert cmd[cmd.index("--ready-file") + 1] == "/tmp/ready.json"
        assert svc["healthcheck"]["test"] == ["CMD", "test", "-s", "/tmp/ready.json"]
        assert svc["healthcheck"]["start_period"] == "120s"  # a cold planner compiles before it is ready
        assert c["services"]["sim"]["depends_on"][name] == {"condition": "service_healthy"}
    assert ["HEALTHCHECK NONE"] == [f"HEALTHCHECK {a}" for a in _args("HEALTHCHECK")]  # one-shot commands too


def test_the_recipes_take_the_simulators_exit_code() -> None:
    head = (ROOT / "docker" / "compose.yaml").read_text().split("\nname:")[0]
    makefile = (ROOT / "Makefile").read_text()
    for text in (head, makefile, (ROOT / "docker" / "README.md").read_text()):
        assert "up --build --abort-on-container-exit --exit-code-from sim" in text


def test_the_tls_override_mounts_certificates_and_uses_tls_everywhere() -> None:
    tls = compose({"MUA_CERTS": "/srv/certs"}, "compose.tls.yaml")["services"]
    base = compose({})["services"]
    for name, role in (("estimator", "estimator"), ("planner", "planner"), ("sim", "sim")):
        cmd = tls[name]["command"]
        assert "/srv/certs:/certs:ro" in tls[name]["volumes"]
        assert cmd[cmd.index("--zenoh-config") + 1] == f"/certs/{role}.json5"
        endpoints = [cmd[i + 1] for i, a in enumerate(cmd) if a in ("--listen", "--connect")]
        assert endpoints and all(ep.startswith("tls/") for ep in endpoints), endpoints
        flags = [a for a in base[name]["command"] if a.startswith("--")]
        assert {f for f in flags} <= {a for a in cmd if a.startswith("--")}  # nothing of the base dropped
    assert "../reports:/reports" in tls["sim"]["volumes"]
