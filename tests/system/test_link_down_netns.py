"""A dead link for 5 s between the position source and the estimator, during a distributed episode.

Estimator, planner and simulator each run in their own network namespace (``bridge.tools.netns``): all
three on one bridged LAN, plus a direct veth pair between the simulator (the position source) and the
estimator. Explicit endpoints, scouting and gossip off, the services' 1 s lease, so a 5 s outage is five
leases: both sides drop the session (no FIN, no RST reaches anyone) and redial after link-up. Two cuts:

- ``source_link``: the simulator reaches the estimator only over the direct pair, and its end goes
  down; the planner keeps its LAN path to the estimator, so no plan may be degraded for want of it;
- ``estimator_host``: the simulator reaches the estimator over the LAN and the estimator's LAN
  interface goes down; the planner loses the estimator too and answers the outage's plans degraded
  ("estimator lost", or a belief query that failed before the loss was noticed).

What must hold in both: the episode completes every iteration, each plan answered at the first
attempt (degraded only with its reason); the estimator accepted exactly the fixes the simulator
published (counted by the same episode in process), none missed, rejected or lost in transport; every
belief the simulator got from the estimator equals the in-process one to 1e-9; no service crashed.
The fixes of the outage wait in the source's advanced publisher cache while the simulator answers its
loop from its last belief predicted forward; after link-up the estimator's advanced subscriber fetches
them (publisher detection and heartbeat recovery) and the simulator waits for that rebuild.

A third test cuts the direct pair under a live 100 Hz ``replay`` (a source that does not wait): all
1,500 fixes accepted, and the final belief equals a smoother fed the whole file in one process.
Skipped with the reason where ``ip netns`` is not allowed. Figures and the outage model: docs/outages.md.
"""

from __future__ import annotations

import json
import os
import re
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from system_stack import FAST_CONFIG, HERE, network_log, read_statuses

from bridge.tools.netns import NetnsLan, netns_unavailable_reason
from bridge.tools.procs import ServiceProcess, wait_for_log

pytestmark = [pytest.mark.system, pytest.mark.timeout(150)]

ROOT = HERE.parents[1]
EST, PLAN, SIM = 0, 1, 2  # host indices
ITERATIONS = 10
OUTAGE_S = 5.0


@pytest.fixture
def lan() -> Iterator[NetnsLan]:
    reason = netns_unavailable_reason()
    if reason:
        pytest.skip(reason)
    net = NetnsLan(3, tag=f"mual{os.getpid() % 100000}").up()
    try:
        net.add_direct_link(SIM, EST)
        yield net
    finally:
        net.down()


def _in_process(config: Path, seed: int) -> tuple[dict[str, Any], int]:
    """The same episode in process: its record and how many fixes it sent to the estimator."""
    from sim.episode import run_episode
    from sim.local import local_ports
    from sim.settings import load_system_config

    cfg = load_system_config(config)
    est, plan = local_ports(cfg.estimator, cfg.map, cfg.planner, cfg.registration)
    sent = [0]
    inner_update = est.update

    def counting_update(*args: Any, **kw: Any) -> Any:
        sent[0] += 1
        return inner_update(*args, **kw)

    est.update = counting_update  # type: ignore[method-assign]
    return run_episode(cfg, est, plan, seed=seed).to_record(), sent[0]


def _watcher(lan: NetnsLan, services: Any, connect: str, out: Path, duration_s: float) -> ServiceProcess:
    """A status probe in the planner's namespace (the test process cannot reach into the namespaces)."""
    code = (
        "import sys; from system_stack import watch_status; "
        "watch_status(sys.argv[1], sys.argv[2], 'estimator', 'e0', sys.argv[3], float(sys.argv[4]))"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE), str(ROOT)])}
    argv = [sys.executable, "-c", code, connect, services.prefix, str(out), str(duration_s)]
    p = ServiceProcess("watch", argv, services.log_dir / "watch.log", prefix=lan.exec_prefix(PLAN), env=env)
    services.procs.append(p)
    return p.start()


def _fallback_times(sim_log: str) -> set[float]:
    """The times the simulator answered from its own prediction (estimator unreachable)."""
    return {
        float(m) for m in re.findall(r"using the last belief \(t=\S+\) predicted to t=(\S+)$", sim_log, re.M)
    }


def _log_time(line: str) -> float:
    """Epoch seconds of a log line stamped by the CLI's logging format (local time, milliseconds)."""
    stamp, ms = line[:23].split(",")
    return time.mktime(time.strptime(stamp, "%Y-%m-%d %H:%M:%S")) + int(ms) / 1000.0


@pytest.mark.parametrize("cut", ["source_link", "estimator_host"])
def test_link_down_5s_during_an_episode_loses_no_fix(
    cut: str, lan: NetnsLan, services: Any, tmp_path: Path
) -> None:
    """``source_link``: only the simulator-estimator veth goes down (the planner keeps the estimator);
    ``estimator_host``: the estimator's LAN interface goes down (the simulator reaches it over the LAN
    only), so the planner loses it too and answers the plans of the outage degraded."""
    cfg_path = tmp_path / "episode.toml"
    cfg_path.write_text(FAST_CONFIG.read_text().replace("iterations = 6", f"iterations = {ITERATIONS}"))
    cfg = str(cfg_path)
    e_lan, e_direct = f"tcp/{lan.address(EST)}:7460", f"tcp/{lan.direct_address(SIM, EST)[1]}:7460"
    p_lan = f"tcp/{lan.address(PLAN)}:7461"
    est = services.start(
        "estimator", "-v", "estimator", "--node-id", "e0", "--status-period", "0.2",
        "--listen", e_lan, "--listen", e_direct, "--config", cfg, prefix=tuple(lan.exec_prefix(EST)),
    )  # fmt: skip
    plan = services.start(
        "planner", "planner", "--listen", p_lan, "--connect", e_lan, "--config", cfg,
        prefix=tuple(lan.exec_prefix(PLAN)),
    )  # fmt: skip
    statuses = tmp_path / "status.jsonl"
    watch = _watcher(lan, services, e_lan, statuses, 120.0)
    out = tmp_path / "out"
    e_sim = e_direct if cut == "source_link" else e_lan  # the simulator's only path to the estimator
    sim = services.start_sim(
        (e_sim, p_lan), cfg, "--seed", "5", "--out", str(out), "--step-period-s", "1.0",
        prefix=tuple(lan.exec_prefix(SIM)),
    )  # fmt: skip
    assert wait_for_log(sim, f"iteration 2/{ITERATIONS} done", 90), sim.log_text(4000)

    def set_link(up: bool) -> None:
        if cut == "source_link":
            lan.set_direct_link(SIM, EST, up=up)
        else:
            lan.set_link(EST, up=up)

    t_down = time.time()
    set_link(False)
    try:
        time.sleep(OUTAGE_S)
    finally:
        set_link(True)
    t_up = time.time()
    assert sim.wait(90) == 0, sim.log_text(4000)
    time.sleep(1.0)  # a few statuses after the last fix
    local, n_published = _in_process(cfg_path, seed=5)

    # the episode: every iteration, every plan answered at the first attempt, never for want of the estimator
    sim_log = sim.log_text()
    net, remote = network_log(out), json.loads((out / "results.json").read_text())["runs"][0]
    assert len(remote["iterations"]) == ITERATIONS + 1 and len(net["plans"]) == ITERATIONS, net
    assert all(p["attempts"] == 1 for p in net["plans"]), net["plans"]
    # Degraded, with its reason: the planner's own reach rule (the robot followed a stale belief during
    # the outage and can fall out of reach) and, only where the planner lost the estimator too, that.
    degraded = {p["iteration"]: p["reason"] for p in net["plans"] if p["degraded"]}
    geometric = {k for k, r in degraded.items() if r.startswith("no candidate reachable")}
    if cut == "source_link":
        assert set(degraded) == geometric, degraded
    else:
        lost = {k for k, r in degraded.items() if "estimator lost" in r or "belief query failed" in r}
        assert lost and set(degraded) == geometric | lost, degraded

    # the outage was seen (longer than the 1 s lease), then the estimator came back and was waited for
    fallback_t = _fallback_times(sim_log)
    assert fallback_t and "estimator (re)appeared: waiting for it to rebuild" in sim_log, sim_log[-4000:]

    # the estimator: exactly the fixes the simulator published, none missed, rejected or lost
    docs = read_statuses(statuses)
    assert docs, watch.log_text(2000)
    episode = net["episode_id"]
    final = docs[-1]["status"]
    counts, totals = final["per_target"][episode], final["counters"]
    assert counts == {"received": n_published, "accepted": n_published}, (counts, n_published)
    for name in ("missed", "missed_transport", "rejected", "dropped_oldest", "internal_error"):
        assert totals.get(name, 0) == 0, (name, totals)

    # nothing reached it over the cut link
    def accepted(doc: dict[str, Any]) -> int:
        return int(doc["status"]["per_target"].get(episode, {}).get("accepted", 0))

    during = [accepted(d) for d in docs if t_down + 0.5 < d["t_wall"] <= t_up]
    if cut == "source_link":  # (a cut estimator host sends the probe no status either)
        assert during and min(during) == max(during), during
    at_up = [accepted(d) for d in docs if d["t_wall"] <= t_up][-1]
    after = [(d["t_wall"] - t_up, accepted(d)) for d in docs if d["t_wall"] > t_up]
    # the fixes of the steps the simulator answered itself went only into the cache: several of them,
    # and the estimator had them all afterwards (the port never sends one twice)
    recovered = len(fallback_t)
    assert recovered >= 3, fallback_t
    target = min(at_up + recovered, n_published)
    t_back = next((dt for dt, n in after if n >= target), None)
    assert t_back is not None, after
    back = next(ln for ln in sim_log.splitlines() if "estimator (re)appeared" in ln)
    t_seen = _log_time(back) - t_up  # the simulator's first step after link-up that reached the estimator

    # every belief the simulator got from the estimator equals the in-process one: no fix was lost
    for rem, loc in zip(remote["iterations"], local["iterations"], strict=True):
        if rem["t_s"] in fallback_t:
            continue
        assert np.allclose(rem["belief_mean"], loc["belief_mean"], rtol=0, atol=1e-9), rem["iteration"]
        assert np.allclose(rem["belief_cov"], loc["belief_cov"], rtol=0, atol=1e-9), rem["iteration"]
    assert remote["iterations"][-1]["t_s"] not in fallback_t

    assert est.running() and plan.running(), services.log_tails()
    for p in services.procs:
        assert "Traceback" not in p.log_text(), p.log_text(3000)
    print(
        f"{cut} down {OUTAGE_S:.0f} s: {n_published} fixes published and accepted; the {recovered} of the "
        f"outage (cache only) all in {t_back:.2f} s after link-up (status period 0.2 s); the "
        f"simulator's next step reached it {t_seen:.2f} s after link-up; simulator fallbacks at t = "
        f"{sorted(fallback_t)}; degraded plans {degraded}; late_filled {totals.get('late_filled', 0)}"
    )


REPLAY_HZ, REPLAY_ROWS = 100.0, 1500  # 15 s


def _write_track(path: Path) -> None:
    """A target at 0.5 m/s sampled at 100 Hz, noise bounded well inside the gate."""
    rng = np.random.default_rng(3)
    noise = np.clip(rng.normal(0.0, 0.05, (REPLAY_ROWS, 2)), -0.1, 0.1)
    lines = ["t,x,y,sigma"]
    for k in range(REPLAY_ROWS):
        t = k / REPLAY_HZ
        lines.append(
            f"{t!r},{float(0.5 * t + noise[k, 0])!r},{float(0.2 * np.sin(0.3 * t) + noise[k, 1])!r},0.1"
        )
    path.write_text("\n".join(lines) + "\n")


def test_link_down_5s_during_a_100hz_replay_loses_no_fix(
    lan: NetnsLan, services: Any, tmp_path: Path
) -> None:
    """A live 100 Hz source (``replay``) keeps publishing through the outage: 500 fixes of it only in
    its 10 s cache. The estimator gets every one, and its final belief is the one of a smoother fed the
    whole file in one process."""
    from bridge.tools.replay import read_rows
    from estimator import SmootherConfig, make_smoother

    csv = tmp_path / "track.csv"
    _write_track(csv)
    e_lan, e_direct = f"tcp/{lan.address(EST)}:7460", f"tcp/{lan.direct_address(SIM, EST)[1]}:7460"
    est = services.start(
        "estimator", "estimator", "--node-id", "e0", "--status-period", "0.2",
        "--listen", e_lan, "--listen", e_direct, prefix=tuple(lan.exec_prefix(EST)),
    )  # fmt: skip
    statuses = tmp_path / "status.jsonl"
    watch = _watcher(lan, services, e_lan, statuses, 120.0)
    replay = services.start(
        "replay", "replay", str(csv), "--target-id", "drone", "--rate", "realtime", "--connect", e_direct,
        "--wait-subscriber", "20", prefix=tuple(lan.exec_prefix(SIM)),
    )  # fmt: skip

    def received() -> int:
        docs = read_statuses(statuses)
        return int(docs[-1]["status"]["per_target"].get("drone", {}).get("received", 0)) if docs else 0

    deadline = time.monotonic() + 60
    while received() < 300 and time.monotonic() < deadline and replay.running():
        time.sleep(0.1)
    assert received() >= 300, (watch.log_text(2000), replay.log_text(2000))
    t_down = time.time()
    lan.set_direct_link(SIM, EST, up=False)
    try:
        time.sleep(OUTAGE_S)
    finally:
        lan.set_direct_link(SIM, EST, up=True)
    t_up = time.time()
    assert replay.wait(60) == 0, replay.log_text(4000)
    out = replay.log_text()
    assert f"published {REPLAY_ROWS} of {REPLAY_ROWS}" in out, out
    assert f"accepted {REPLAY_ROWS}, rejected 0" in out, out

    docs = read_statuses(statuses)
    final = docs[-1]["status"]
    counts, totals = final["per_target"]["drone"], final["counters"]
    assert counts == {"received": REPLAY_ROWS, "accepted": REPLAY_ROWS}, counts
    for name in ("missed", "missed_transport", "rejected", "dropped_oldest", "internal_error"):
        assert totals.get(name, 0) == 0, (name, totals)

    def n_accepted(doc: dict[str, Any]) -> int:
        return int(doc["status"]["per_target"].get("drone", {}).get("accepted", 0))

    during = [n_accepted(d) for d in docs if t_down + 0.5 < d["t_wall"] <= t_up]
    assert during and min(during) == max(during), during  # nothing came over the cut link
    at_up = during[-1]
    # after link-up: when the outage's 500 fixes had arrived (accepted or queued), and were processed
    want = at_up + int(OUTAGE_S * REPLAY_HZ)
    after = [d for d in docs if d["t_wall"] > t_up]
    t_arrived = next(
        (d["t_wall"] - t_up for d in after if n_accepted(d) + d["status"]["queued"] >= want), None
    )
    t_done = next((d["t_wall"] - t_up for d in after if n_accepted(d) >= want), None)
    assert t_arrived is not None and t_done is not None, [
        (n_accepted(d), d["status"]["queued"]) for d in after
    ]
    backlog = max(d["status"]["queued"] for d in after)

    code = (
        "import sys; sys.path[:0] = sys.argv[1:3]; "
        "from system_stack import print_belief; print_belief(*sys.argv[3:])"
    )
    argv = [sys.executable, "-c", code, str(HERE), str(ROOT), e_lan, services.prefix, "drone"]
    probe = lan.run_in(PLAN, argv, timeout_s=30)  # the test process cannot reach into the namespaces
    assert probe.returncode == 0, probe.stderr[-2000:]
    got = json.loads(probe.stdout.strip().splitlines()[-1])
    rows, _ = read_rows(csv)
    s = make_smoother(SmootherConfig())
    for r in rows:
        b = s.update(r.t, np.array([r.x, r.y]), sigma=r.sigma)
    assert got["t"] == b.t
    assert np.allclose(got["mean"], b.mean, rtol=0, atol=1e-9) and np.allclose(
        got["cov"], b.cov, rtol=0, atol=1e-9
    )
    assert est.running(), est.log_text(3000)
    for p in services.procs:
        assert "Traceback" not in p.log_text(), p.log_text(3000)
    print(
        f"replay at 100 Hz, link down {OUTAGE_S:.0f} s: {REPLAY_ROWS} published and accepted; {at_up} before "
        f"link-up, the outage's {want - at_up} arrived {t_arrived:.2f} s and were processed {t_done:.2f} s "
        f"after it (largest queue {backlog}; status period 0.2 s); late_filled {totals.get('late_filled', 0)}"
    )
