"""A Dask cluster across two network namespaces: ``dask scheduler`` and ``mua-nbv experiment
--executor dask`` in one, a ``dask worker`` in the other (its own HOME: no ground-truth cache, no
shared report folder), and the experiment's results equal to an in-process run."""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from bridge.tools.netns import NetnsLan, netns_unavailable_reason
from bridge.tools.procs import ServiceProcess, wait_for_log
from sim.experiments import base_config, plan_runs, run_experiment
from sim.presets import PRESETS
from sim.report import strip_timing

pytestmark = [pytest.mark.system, pytest.mark.timeout(240)]

DASK = str(Path(sys.executable).with_name("dask"))
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def lan() -> Iterator[NetnsLan]:
    reason = netns_unavailable_reason()
    if reason:
        pytest.skip(reason)
    if not Path(DASK).exists():
        pytest.skip("the dask extra is not installed (no `dask` command beside the interpreter)")
    net = NetnsLan(2, tag=f"muad{os.getpid() % 100000}").up()
    try:
        yield net
    finally:
        net.down()


def test_experiment_on_a_worker_in_another_namespace(lan: NetnsLan, tmp_path: Path) -> None:
    address = f"tcp://{lan.address(0)}:8786"
    procs: list[ServiceProcess] = []

    def start(name: str, host: int, argv: list[str], home: Path) -> ServiceProcess:
        home.mkdir(parents=True, exist_ok=True)
        env = {**os.environ, "HOME": str(home), "PYTHONPATH": str(ROOT)}
        p = ServiceProcess(
            name, argv, tmp_path / f"{name}.log", prefix=lan.exec_prefix(host), env=env, cwd=ROOT
        )
        procs.append(p)
        return p.start()

    try:
        scheduler = start(
            "scheduler",
            0,
            [DASK, "scheduler", "--host", lan.address(0), "--port", "8786", "--no-dashboard"],
            tmp_path / "h0",
        )
        assert wait_for_log(scheduler, "Scheduler at", 60), scheduler.log_text(3000)
        worker = start(
            "worker",
            1,
            [
                DASK,
                "worker",
                address,
                "--nworkers",
                "1",
                "--nthreads",
                "1",
                "--host",
                lan.address(1),
                "--no-dashboard",
                "--local-directory",
                str(tmp_path / "h1" / "scratch"),
                "--name",
                "remote",
            ],
            tmp_path / "h1",
        )
        assert wait_for_log(worker, "Registered to", 60), worker.log_text(3000)
        out = tmp_path / "h0" / "out"
        cli = start(
            "experiment",
            0,
            [
                sys.executable,
                "-m",
                "bridge",
                "experiment",
                "--preset",
                "smoke",
                "--seeds",
                "2",
                "--iterations",
                "2",
                "--executor",
                "dask",
                "--scheduler",
                address,
                "--out",
                str(out),
                "--no-progress",
            ],
            tmp_path / "h0",
        )
        assert cli.wait(180) == 0, cli.log_text(4000)
    finally:
        for p in reversed(procs):
            p.stop(10.0)
    assert "dask executor on " + address in cli.log_text()
    # the worker rendered its own ground truth: it had no cache under its HOME before
    assert list((tmp_path / "h1" / ".cache" / "mua-nbv").glob("gt-*.npz"))
    remote = json.loads((out / "results.json").read_text())["runs"]

    exp = PRESETS["smoke"]
    cache = {"sim": {"cache_dir": str(tmp_path / "local-cache")}, "episode": {"iterations": 2}}
    local = run_experiment(plan_runs(exp, base_config(exp, cache), seeds=2), workers=1, progress=False)
    for rec in remote:
        rec["config"]["sim"]["cache_dir"] = str(tmp_path / "local-cache")  # the one field that differs
    assert strip_timing(remote) == strip_timing([json.loads(json.dumps(r.to_record())) for r in local])
