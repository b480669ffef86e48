"""``mua-nbv bench``: run the benchmarks and print p50/p99 per stage with the machine they ran on.

Speed targets are measured here, never asserted in tests. Each target is a module with
``run(quick: bool) -> dict`` (see the bench modules of each package).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

HELP = "measure latencies (estimator, mapping, planner, registration, bridge, loop, ingest, executors)"
DESCRIPTION = (
    "Run one benchmark target or all of them; prints a table per target with the machine it ran on "
    "and, with --out, writes one JSON file per target. Example: mua-nbv bench estimator"
)

TARGETS: dict[str, str] = {
    "estimator": "mua_bench.estimator",
    "mapping": "mua_bench.mapping",
    "planner": "mua_bench.planner",
    "joint": "mua_bench.joint",
    "registration": "mua_bench.registration",
    "loop": "mua_bench.loop",
    "bridge": "mua_bench.bridge",
    "bridge-system": "mua_bench.bridge_system",
    "planner-ingest": "mua_bench.ingest",
    "estimator-load": "mua_bench.estimator_load",
    "experiment": "mua_bench.experiment",
    "soak": "mua_bench.soak",
    "ros": "mua_bench.ros",
}
#: The extra a target cannot run without (checked for every target before the first one starts) ...
REQUIRED_EXTRAS: dict[str, str] = {"experiment": "dask"}
#: ... and the extra whose absence only drops the comparison rows (said once, up front).
OPTIONAL_EXTRAS: dict[str, str] = {"mapping": "bench", "planner": "bench"}
#: Not part of ``all``: they run for as long as they are told (``--minutes``).
LONG_TARGETS = ("soak",)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("target", choices=[*TARGETS, "all"], help="what to measure")
    p.add_argument(
        "--quick", action="store_true", help="a few iterations only (a smoke run, not a measurement)"
    )
    p.add_argument("--out", type=Path, default=None, help="folder for one JSON file per target")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (none when not a terminal)")
    p.add_argument(
        "--minutes", type=float, default=None, help="how long the soak runs (min; default: 30); soak only"
    )
    p.add_argument(
        "--kill-every",
        type=float,
        default=None,
        metavar="MIN",
        help="soak only: kill -9 and restart both services (with --state-dir) every MIN minutes, counting "
        "what was lost; with --out, progress.jsonl there is written as the run goes",
    )


def machine_info() -> dict[str, Any]:
    """What the numbers were measured on."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            names = [ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")]
        if names:
            cpu = names[0]
    except OSError:
        pass
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "loadavg_1m": round(load[0], 2),
        "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def format_result(result: dict[str, Any]) -> str:
    lines = [f"== {result.get('name', '?')} =="]
    rows = result.get("rows", [])
    keys = ["stage", "p50_ms", "p99_ms", "n"]
    extra = sorted({k for r in rows for k in r} - set(keys))
    header = keys + extra
    table = [[_fmt(r.get(k, "")) for k in header] for r in rows]
    widths = [max(len(h), *(len(row[i]) for row in table)) if table else len(h) for i, h in enumerate(header)]
    lines.append("  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)))
    lines.extend("  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in table)
    lines.extend(f"note: {n}" for n in result.get("notes", []))
    return "\n".join(lines)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


def _check_extras(names: list[str]) -> None:
    """Stop before any benchmark runs if one needs a missing extra; say which comparisons are skipped."""
    from mua_config.extras import install_hint, missing_modules, require_extra

    for name in names:
        if name in REQUIRED_EXTRAS:
            require_extra(REQUIRED_EXTRAS[name], f"bench {name}")
    for name in names:
        extra = OPTIONAL_EXTRAS.get(name)
        if extra and missing_modules(extra):
            print(
                f"bench {name}: comparison rows skipped without the {extra} extra: {install_hint(extra)}",
                file=sys.stderr,
            )


def run(args: argparse.Namespace) -> int:
    names = [n for n in TARGETS if n not in LONG_TARGETS] if args.target == "all" else [args.target]
    minutes = getattr(args, "minutes", None)
    if minutes is not None and not (0 < minutes <= 24 * 60):
        print(f"--minutes must be in (0, 1440], got {minutes!r}", file=sys.stderr)
        return 2
    kill_every = getattr(args, "kill_every", None)
    if kill_every is not None and (args.target != "soak" or not 0 < kill_every <= 24 * 60):
        print(
            f"--kill-every needs the soak target and a value in (0, 1440], got {kill_every!r}",
            file=sys.stderr,
        )
        return 2
    _check_extras(names)
    info = machine_info()
    print(
        f"machine: {info['cpu']} x{info['cores']} cores, python {info['python']}, load {info['loadavg_1m']}"
    )
    status = 0
    from tqdm import tqdm

    show = len(names) > 1 and not args.no_progress and sys.stderr.isatty()
    bar = tqdm(names, unit="target", disable=not show, dynamic_ncols=True)
    for name in bar:
        bar.set_postfix_str(name)
        try:
            module = importlib.import_module(TARGETS[name])
        except ModuleNotFoundError as exc:
            print(f"{name}: benchmark not available ({exc})", file=sys.stderr)
            status = 1
            continue
        long_run = name in LONG_TARGETS
        if long_run:
            result = module.run(quick=args.quick, minutes=minutes, kill_every=kill_every, out=args.out)
        else:
            result = module.run(quick=args.quick)
        result["machine"] = info
        result["command"] = (
            f"mua-nbv bench {name}"
            + (" --quick" if args.quick else "")
            + (f" --minutes {minutes:g}" if long_run and minutes is not None else "")
            + (f" --kill-every {kill_every:g}" if long_run and kill_every is not None else "")
        )
        tqdm.write(format_result(result))
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / f"{name}.json").write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return status
