"""Faults with real processes: kill -9 the estimator or the planner mid-episode and restart it.

Estimator lost: the planner notices within 2 s (liveliness), answers degraded plans from the last
belief meanwhile, returns to normal once the estimator is back, and the episode completes.
Planner lost: the simulator's plan query gets no answer, is retried and logged clearly; after the
restart the episode goes on and completes.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from system_stack import FAST_CONFIG, FAULTS_CONFIG, network_log, read_run

from bridge.tools.procs import wait_for_log

pytestmark = [pytest.mark.system, pytest.mark.timeout(150)]

ITERATIONS = 8  # faults.toml


def _start_stack(services, out: Path, *sim_extra: str):  # type: ignore[no-untyped-def]
    cfg = str(FAULTS_CONFIG)
    est_args = ("estimator", "--node-id", "e0", "--config", cfg)
    est = services.start_service("estimator", *est_args)
    e_ep = est.endpoints[0]
    plan_args = ("planner", "--connect", e_ep, "--node-id", "p0", "--config", cfg)
    plan = services.start_service("planner", *plan_args)
    p_ep = plan.endpoints[0]
    # Paced like a robot executing one viewpoint per 1.5 s, so the restart happens mid-episode.
    sim = services.start_sim(
        (e_ep, p_ep), cfg, "--seed", "3", "--out", str(out), "--step-period-s", "1.5", *sim_extra
    )
    return est, plan, sim, est_args, plan_args


def test_estimator_killed_and_restarted_mid_episode(services, probe_factory, tmp_path: Path) -> None:
    out = tmp_path / "out"
    est, plan, sim, est_args, _ = _start_stack(services, out)
    probe = probe_factory([est.endpoints[0], plan.endpoints[0]])
    assert wait_for_log(sim, f"iteration 2/{ITERATIONS} done", 60), sim.log_text(3000)

    est.kill9()
    t_kill = time.monotonic()
    lost = probe.status("planner", "p0", timeout_s=5.0, until=lambda s: not s["estimator_alive"])
    assert time.monotonic() - t_kill < 2.0, "the planner took more than 2 s to notice the lost estimator"
    assert lost["counters"]["estimator_lost"] == 1
    degraded = probe.status(
        "planner", "p0", timeout_s=10.0, until=lambda s: s["counters"].get("plan.degraded", 0) >= 1
    )
    assert not degraded["estimator_alive"]

    # Same endpoint (the port it had bound): planner and simulator redial it.
    services.start_service("estimator", *est_args, listen=est.endpoints[0])
    back = probe.status("planner", "p0", timeout_s=10.0, until=lambda s: s["estimator_alive"])
    assert back["counters"]["estimator_up"] == 2

    assert sim.wait(90) == 0, sim.log_text(4000)
    net = network_log(out)
    flags = [p["degraded"] for p in net["plans"]]
    assert len(flags) == ITERATIONS and any(flags), flags
    assert not flags[-1], f"the planner did not return to normal after the restart: {net['plans']}"
    assert any("estimator lost" in p["reason"] for p in net["plans"])
    assert net["estimator_fallbacks"] >= 1  # the simulator's own belief answers while it was gone
    run = read_run(out)
    assert len(run["completeness"]) == ITERATIONS + 1 and run["completeness"][-1] > run["completeness"][0]
    assert [it["degraded"] for it in run["iterations"][1:]] == flags
    assert plan.running(), "the planner must survive the estimator's crash"


def test_planner_killed_and_restarted_mid_episode(services, probe_factory, tmp_path: Path) -> None:
    out = tmp_path / "out"
    est, plan, sim, _, plan_args = _start_stack(services, out, "--plan-timeout-s", "3", "--plan-retries", "6")
    probe = probe_factory([est.endpoints[0], plan.endpoints[0]])
    assert wait_for_log(sim, f"iteration 2/{ITERATIONS} done", 60), sim.log_text(3000)

    plan.kill9()
    assert wait_for_log(sim, "(attempt 1 of 7)", 20), sim.log_text(3000)  # the query failed, clearly logged
    assert sim.running()  # ... and is being retried, not given up
    services.start_service("planner", *plan_args, listen=plan.endpoints[0])
    assert probe.wait_alive("planner", 20)

    assert sim.wait(90) == 0, sim.log_text(4000)
    log = sim.log_text()
    assert "no planner answered" in log
    net = network_log(out)
    attempts = [p["attempts"] for p in net["plans"]]
    assert len(attempts) == ITERATIONS and max(attempts) >= 2, attempts
    assert not any(p["degraded"] for p in net["plans"])
    run = read_run(out)
    assert len(run["completeness"]) == ITERATIONS + 1
    assert est.running()
    status = probe.status("planner", "p0", until=lambda s: s["counters"].get("plan.answered", 0) >= 1)
    # the restarted planner answered the rest: the plans after the kill, and the one in flight at the kill
    # too when its retry reached the new planner (which depends on when the kill lands)
    assert status["counters"]["plan.answered"] in (ITERATIONS - 2, ITERATIONS - 1), status["counters"]


def test_plan_query_without_any_planner_fails_clearly(services, tmp_path: Path) -> None:
    """No planner ever: the simulator gives up after its retries with a one-line reason and exit code 1."""
    e_ep = services.start_service("estimator", "estimator", "--node-id", "e0").endpoints[0]
    sim = services.start_sim((e_ep,), FAST_CONFIG, "--wait-services-s", "2", "--out", str(tmp_path / "out"))
    assert sim.wait(60) == 1, sim.log_text(3000)
    assert "no planner alive" in sim.log_text()
    assert not (tmp_path / "out" / "results.json").exists()
