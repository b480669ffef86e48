"""The distributed demo (what ``make demo`` runs): estimator, planner and simulator as three processes.

All three talk over Zenoh on loopback with explicit endpoints on free ports, multicast scouting and
shared memory off. Topology (a full mesh of peers, no router):

    estimator  listens on E
    planner    listens on P, connects to E
    simulator  connects to E and P

The simulator runs one episode and writes the report folder; its progress lines are relayed to the
terminal. Every process started here is stopped on the way out: after success, failure, timeout or
Ctrl-C.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from bridge.tools.procs import ServiceProcess, bridge_command, free_tcp_port, running, tcp_endpoint

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DemoConfig:
    out_dir: Path
    seed: int = 0
    host: str = "127.0.0.1"
    timeout_s: float = 110.0
    config_path: Path | None = None  # one TOML file; each service reads its own tables
    extra_sim_args: tuple[str, ...] = ()
    verbose: int = 0
    prefix: str = "mua"
    episode_id: str | None = None


@dataclass
class DemoOutcome:
    returncode: int
    message: str
    elapsed_s: float
    logs: dict[str, Path] = field(default_factory=dict)


def service_commands(cfg: DemoConfig, est_port: int, plan_port: int) -> dict[str, list[str]]:
    """The three command lines (``python -m bridge ...``) with their endpoints."""
    e_ep, p_ep = tcp_endpoint(cfg.host, est_port), tcp_endpoint(cfg.host, plan_port)
    common: list[str] = ["--prefix", cfg.prefix]
    verb = ["-" + "v" * cfg.verbose] if cfg.verbose else []
    conf = ["--config", str(cfg.config_path)] if cfg.config_path else []
    sim_extra = list(cfg.extra_sim_args)
    if cfg.episode_id:
        sim_extra += ["--episode-id", cfg.episode_id]
    return {
        "estimator": bridge_command(*verb, "estimator", "--listen", e_ep, *common, *conf),
        "planner": bridge_command(*verb, "planner", "--listen", p_ep, "--connect", e_ep, *common, *conf),
        "sim": bridge_command(
            *verb,
            "sim",
            "--connect",
            e_ep,
            "--connect",
            p_ep,
            *common,
            *conf,
            "--seed",
            str(cfg.seed),
            "--out",
            str(cfg.out_dir),
            *sim_extra,
        ),
    }


def run_demo(cfg: DemoConfig, echo: Callable[[str], None] | None = None) -> DemoOutcome:
    """Run the three processes until the simulator is done; ``echo`` receives the simulator's output lines."""
    out = Path(cfg.out_dir)
    logs_dir = out / "logs"
    logs_dir.mkdir(parents=True, exist_ok=True)
    est_port = free_tcp_port(cfg.host)
    plan_port = free_tcp_port(cfg.host)
    while plan_port == est_port:
        plan_port = free_tcp_port(cfg.host)
    cmds = service_commands(cfg, est_port, plan_port)
    procs = {name: ServiceProcess(name, argv, logs_dir / f"{name}.log") for name, argv in cmds.items()}
    for p in procs.values():
        p.log_path.unlink(missing_ok=True)
    paths = {name: p.log_path for name, p in procs.items()}
    t0 = time.monotonic()
    with running(procs["estimator"], procs["planner"]), running(procs["sim"]):
        relay = _LogRelay(procs["sim"].log_path, echo)
        while True:
            relay.poll()
            rc = procs["sim"].returncode()
            if rc is not None:
                relay.poll()
                break
            for name in ("estimator", "planner"):
                if not procs[name].running():
                    code = procs[name].returncode()
                    msg = f"{name} exited early (code {code}):\n{procs[name].log_text(2000)}"
                    return DemoOutcome(1, msg, time.monotonic() - t0, paths)
            if time.monotonic() - t0 > cfg.timeout_s:
                msg = f"simulator did not finish within {cfg.timeout_s:.0f} s:\n{procs['sim'].log_text(2000)}"
                return DemoOutcome(1, msg, time.monotonic() - t0, paths)
            time.sleep(0.1)
    elapsed = time.monotonic() - t0
    if rc != 0:
        return DemoOutcome(
            rc, f"simulator failed (code {rc}):\n{procs['sim'].log_text(3000)}", elapsed, paths
        )
    return DemoOutcome(0, f"report written to {out} in {elapsed:.1f} s", elapsed, paths)


#: Lines pybullet prints on import (not progress, not a problem).
_NOISE = ("pybullet build time", "argv[0]=")


class _LogRelay:
    """Hands every new complete line of a growing log file to ``echo``."""

    def __init__(self, path: Path, echo: Callable[[str], None] | None) -> None:
        self.path = path
        self.echo = echo
        self._pos = 0
        self._partial = ""

    def poll(self) -> None:
        if self.echo is None:
            return
        try:
            with open(self.path, errors="replace") as f:
                f.seek(self._pos)
                chunk = f.read()
                self._pos = f.tell()
        except FileNotFoundError:
            return
        text = self._partial + chunk
        lines = text.split("\n")
        self._partial = lines.pop()
        for line in lines:
            if not line.startswith(_NOISE):
                self.echo(line)
