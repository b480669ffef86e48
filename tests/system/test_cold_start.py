"""Cold start of a read-only install: the planner compiles its numba kernels into the user's cache
(not beside the read-only source) before it declares itself alive, so the first plan, with the
simulator's default plan timeout, is answered and never waits for the compiler.

The install is a copy of the packages mounted read-only (a private mount namespace: the tests run as
root, for whom file modes would not stop a write); the cache folder starts empty."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from system_payloads import synthetic_frame

from bridge.clients import ZenohEstimatorPort, ZenohPlannerPort
from bridge.tools.procs import ServiceProcess, bridge_command
from bridge.tools.sim_node import SimNodeOptions
from sim.ports import PlanRequest

pytestmark = [pytest.mark.system, pytest.mark.slow, pytest.mark.timeout(240)]

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("mua_config", "estimator", "mapping", "planner", "bridge", "sim")
_RO = 'mount --bind "$0" "$0" && mount -o remount,bind,ro "$0" "$0" && exec "$@"'


def read_only_prefix(path: Path) -> list[str]:
    """A command prefix that runs its command with ``path`` mounted read-only (skips where not permitted)."""
    prefix = ["unshare", "--mount", "--propagation", "private", "sh", "-c", _RO, str(path)]
    if shutil.which("unshare") is None:
        pytest.skip("unshare not installed: cannot mount the install read-only")
    probe = subprocess.run([*prefix, "sh", "-c", f"! touch {path}/probe"], capture_output=True, timeout=10)
    if probe.returncode != 0:
        pytest.skip(f"a read-only mount namespace is not permitted here: {probe.stderr.decode().strip()}")
    return prefix


def test_read_only_install_compiles_before_alive_and_answers_the_first_plan(
    tmp_path: Path, prefix: str
) -> None:
    install, cache = tmp_path / "site", tmp_path / "cache"
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, install / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    before = sorted(p.relative_to(install) for p in install.rglob("*"))
    ro = read_only_prefix(install)
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "MUA_NBV_NUMBA")}
    env.update(PYTHONPATH=str(install), XDG_CACHE_HOME=str(cache), PYTHONDONTWRITEBYTECODE="1")
    procs: list[ServiceProcess] = []

    def start(name: str, *args: str) -> list[str]:
        p = ServiceProcess(
            name,
            bridge_command(name, "--listen", "tcp/127.0.0.1:0", "--prefix", prefix, *args),
            tmp_path / f"{name}.log",
            prefix=ro,
            env=env,
            cwd=tmp_path,
            ready_file=tmp_path / f"{name}.ready",
        )
        procs.append(p.start())
        endpoints = p.wait_ready(180.0)
        assert endpoints, p.log_text(3000)
        return endpoints

    try:
        e_ep = start("estimator", "--node-id", "e0")
        assert not list(cache.rglob("*.nbi"))  # the estimator compiles no planner kernel
        p_ep = start("planner", "--connect", e_ep[0], "--node-id", "p0")
        compiled = list(cache.rglob("*.nbi"))
        assert compiled, procs[-1].log_text(3000)  # compiled before the planner reported itself ready
        _first_plan([e_ep[0], p_ep[0]], prefix)
        assert sorted(p.relative_to(install) for p in install.rglob("*")) == before  # nothing written there
    finally:
        for p in procs:
            p.stop(5.0)


def _first_plan(connect: list[str], prefix: str) -> None:
    from bridge.net.session import ZenohSettings, open_session

    settings = ZenohSettings(connect=tuple(connect), prefix=prefix)
    with open_session(settings) as session:
        est = ZenohEstimatorPort(session, settings.keys, "cold", timeout_s=10.0)
        plan = ZenohPlannerPort(session, settings.keys, "cold", SimNodeOptions().plan_timeout_s, 0)
        est.update(0.0, np.array([0.0, 0.0]))
        est.update(1.0, np.array([0.5, 0.0]))
        plan.integrate(synthetic_frame(t_s=1.0, object_xy=(0.5, 0.0)))
        result = plan.plan(
            PlanRequest(t_s=1.0, dt_s=1.0, robot_pose=(0.5, -1.7, np.pi / 2), limits=(1.0, 1.6), rng_seed=3)
        )
        assert not result.degraded and np.isfinite(result.expected_score)
