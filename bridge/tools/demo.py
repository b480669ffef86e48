"""The distributed demo (what ``make demo`` runs): estimator, planner and simulator as three processes.

All three talk over Zenoh on loopback with explicit endpoints, multicast scouting, gossip and shared
memory off. Topology (a full mesh of peers, no router):

    estimator  listens on E (port 0: it binds a free port and reports it in its ready file)
    planner    listens on P (the same way), connects to E
    simulator  connects to E and P, listens nowhere

Each service is started only once the one before it has reported its endpoint, so no port is ever
chosen by anyone but the service that binds it.

The simulator runs one episode and writes the report folder; its progress lines are relayed to the
terminal. Every process started here is stopped on the way out: after success, failure, timeout or
Ctrl-C.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from bridge.tools.procs import ServiceProcess, ServiceStartError, bridge_command, running, tcp_endpoint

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


def _common(cfg: DemoConfig) -> tuple[list[str], list[str]]:
    verb = ["-" + "v" * cfg.verbose] if cfg.verbose else []
    conf = ["--config", str(cfg.config_path)] if cfg.config_path else []
    return verb, ["--prefix", cfg.prefix, *conf]


def estimator_command(cfg: DemoConfig) -> list[str]:
    """``python -m bridge estimator`` listening on a port it picks itself."""
    verb, common = _common(cfg)
    return bridge_command(*verb, "estimator", "--listen", tcp_endpoint(cfg.host, 0), *common)


def planner_command(cfg: DemoConfig, e_ep: str) -> list[str]:
    """``python -m bridge planner`` listening on a port it picks itself, connected to the estimator."""
    verb, common = _common(cfg)
    return bridge_command(*verb, "planner", "--listen", tcp_endpoint(cfg.host, 0), "--connect", e_ep, *common)


def sim_command(cfg: DemoConfig, e_ep: str, p_ep: str) -> list[str]:
    """``python -m bridge sim`` connected to both services (it listens nowhere)."""
    verb, common = _common(cfg)
    sim_extra = list(cfg.extra_sim_args)
    if cfg.episode_id:
        sim_extra += ["--episode-id", cfg.episode_id]
    return bridge_command(
        *verb,
        "sim",
        "--connect",
        e_ep,
        "--connect",
        p_ep,
        *common,
        "--seed",
        str(cfg.seed),
        "--out",
        str(cfg.out_dir),
        *sim_extra,
    )


def _start_service(proc: ServiceProcess, stack: contextlib.ExitStack, timeout_s: float) -> str:
    stack.enter_context(running(proc))
    endpoints = proc.wait_ready(timeout_s)
    if not endpoints:
        raise ServiceStartError(f"{proc.name} reported no listen endpoint; its log:\n{proc.log_text(2000)}")
    return endpoints[0]


def run_demo(cfg: DemoConfig, echo: Callable[[str], None] | None = None) -> DemoOutcome:
    """Run the three processes until the simulator is done; ``echo`` receives the simulator's output lines."""
    out = Path(cfg.out_dir)
    logs_dir = out / "logs"
    logs_dir.mkdir(parents=True, exist_ok=True)
    names = ("estimator", "planner", "sim")
    paths = {name: logs_dir / f"{name}.log" for name in names}
    for path in paths.values():
        path.unlink(missing_ok=True)
    t0 = time.monotonic()
    with contextlib.ExitStack() as stack:
        est = ServiceProcess(
            "estimator", estimator_command(cfg), paths["estimator"], ready_file=logs_dir / "estimator.ready"
        )
        try:
            e_ep = _start_service(est, stack, cfg.timeout_s)
            plan = ServiceProcess(
                "planner", planner_command(cfg, e_ep), paths["planner"], ready_file=logs_dir / "planner.ready"
            )
            p_ep = _start_service(plan, stack, cfg.timeout_s)
        except ServiceStartError as exc:
            return DemoOutcome(1, str(exc), time.monotonic() - t0, paths)
        sim = ServiceProcess("sim", sim_command(cfg, e_ep, p_ep), paths["sim"])
        stack.enter_context(running(sim))
        relay = _LogRelay(sim.log_path, echo)
        while True:
            relay.poll()
            rc = sim.returncode()
            if rc is not None:
                relay.poll()
                break
            for service in (est, plan):
                if not service.running():
                    code = service.returncode()
                    msg = f"{service.name} exited early (code {code}):\n{service.log_text(2000)}"
                    return DemoOutcome(1, msg, time.monotonic() - t0, paths)
            if time.monotonic() - t0 > cfg.timeout_s:
                msg = f"simulator did not finish within {cfg.timeout_s:.0f} s:\n{sim.log_text(2000)}"
                return DemoOutcome(1, msg, time.monotonic() - t0, paths)
            time.sleep(0.1)
    elapsed = time.monotonic() - t0
    if rc != 0:
        return DemoOutcome(rc, f"simulator failed (code {rc}):\n{sim.log_text(3000)}", elapsed, paths)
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
