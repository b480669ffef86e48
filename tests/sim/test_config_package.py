"""``mua_config`` stands alone: a fresh interpreter imports it without numpy or any package of ours,
and ``sim.config`` re-exports the very same objects."""

from __future__ import annotations

import json
import subprocess
import sys

import mua_config
import sim.config

OURS = ("estimator", "mapping", "planner", "sim", "bridge")


def test_mua_config_imports_only_the_standard_library() -> None:
    code = (
        "import json, sys; import mua_config; print(json.dumps(sorted(m.split('.')[0] for m in sys.modules)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    loaded = set(json.loads(out.stdout))
    assert "mua_config" in loaded
    assert not loaded & {*OURS, "numpy", "zenoh", "pybullet"}


def test_sim_config_is_the_same_loader() -> None:
    for name in mua_config.__all__:
        assert getattr(sim.config, name) is getattr(mua_config, name)
