"""Helpers shared by the system tests: reading reports, the in-process reference, leftover processes."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from sim.report import strip_timing

HERE = Path(__file__).resolve().parent
FAST_CONFIG = HERE / "fast.toml"
FAULTS_CONFIG = HERE / "faults.toml"
REGISTRATION_CONFIG = HERE / "registration.toml"


def read_run(out_dir: Path) -> dict[str, Any]:
    """The single run of a report folder, without wall-clock fields and the (random) episode id."""
    doc = json.loads((Path(out_dir) / "results.json").read_text())
    assert len(doc["runs"]) == 1
    run = strip_timing(doc["runs"][0])
    run.pop("episode_id")
    return run


def in_process_run(config_path: Path | None, seed: int) -> dict[str, Any]:
    """The same episode through the in-process ports (``sim.local``), as a comparable record."""
    from sim.episode import run_episode
    from sim.local import local_ports
    from sim.settings import load_system_config

    cfg = load_system_config(config_path)
    est, plan = local_ports(cfg.estimator, cfg.map, cfg.planner, cfg.registration)
    run = strip_timing(run_episode(cfg, est, plan, seed=seed).to_record())
    run.pop("episode_id")
    return run


def network_log(out_dir: Path) -> dict[str, Any]:
    return json.loads((Path(out_dir) / "network.json").read_text())


def pids_with_arg(needle: str) -> list[int]:
    """Pids of live processes whose command line contains ``needle`` (leftover check)."""
    pids = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (proc / "stat").read_text().split(") ", 1)[1][:1]
        except (FileNotFoundError, ProcessLookupError, PermissionError, IndexError):
            continue
        if needle in cmdline and state != "Z":
            pids.append(int(proc.name))
    return pids


def first_difference(a: Any, b: Any, path: str = "") -> str | None:
    """Where two JSON-like values first differ (None if equal), for readable assertion messages."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{path}.{k}: only in {'second' if k not in a else 'first'}"
            d = first_difference(a[k], b[k], f"{path}.{k}")
            if d:
                return d
        return None
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{path}: lengths {len(a)} != {len(b)}"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            d = first_difference(x, y, f"{path}[{i}]")
            if d:
                return d
        return None
    return None if a == b else f"{path}: {a!r} != {b!r}"


def watch_status(
    connect: str, prefix: str, node: str, node_id: str, out_path: str, duration_s: float
) -> None:
    """Append every status of ``node/node_id`` to ``out_path`` as ``{"t_wall", "status"}`` JSON lines for
    ``duration_s`` seconds (a probe run as its own process where the test cannot reach, e.g. a namespace:
    ``python -c "from system_stack import watch_status; watch_status(...)"``)."""
    from bridge.net.session import ZenohSettings, open_session

    settings = ZenohSettings(connect=(connect,), prefix=prefix)
    with open(out_path, "a", encoding="utf-8") as out, open_session(settings) as session:

        def write(sample: Any) -> None:
            doc = {"t_wall": time.time(), "status": json.loads(sample.payload.to_bytes())}
            out.write(json.dumps(doc) + "\n")
            out.flush()

        sub = session.declare_subscriber(settings.keys.status(node, node_id), write)
        try:
            time.sleep(duration_s)
        finally:
            sub.undeclare()


def read_statuses(path: Path) -> list[dict[str, Any]]:
    """The lines ``watch_status`` wrote (a partly written last line is skipped; no file yet: none)."""
    docs: list[dict[str, Any]] = []
    if not Path(path).exists():
        return docs
    for line in Path(path).read_text().splitlines():
        try:
            docs.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return docs


def print_belief(connect: str, prefix: str, target_id: str) -> None:
    """Print the estimator's latest belief of ``target_id`` as JSON ``{"t", "mean", "cov"}`` (a one-shot
    probe run as its own process where the test cannot reach, like ``watch_status``)."""
    from bridge.net.session import ZenohSettings, open_session
    from bridge.wire import codecs

    settings = ZenohSettings(connect=(connect,), prefix=prefix)
    replies: list[Any] = []
    with open_session(settings) as session:
        deadline = time.monotonic() + 10.0  # the session's routes may need a moment after connecting
        while not replies and time.monotonic() < deadline:
            got = session.get(settings.keys.belief_at(target_id), timeout=2.0)
            replies = [r for r in got if r.ok is not None]
            if not replies:
                time.sleep(0.2)
    if not replies:
        raise SystemExit(f"no belief of {target_id!r}")
    b = codecs.decode_belief_single(replies[0].ok.payload.to_bytes())
    print(json.dumps({"t": b.t, "mean": b.mean.tolist(), "cov": b.cov.tolist()}))
