"""Chosen views of the paper presets, recorded view by view, to check that a speed change is exact.

``record OUT.json`` runs every setting x method of the paper presets for the given seeds in this
process (``sim.experiments.run_one``) and stores, per iteration, the chosen base pose, the candidate
index and the expected score as exact float bit patterns (``float.hex``), plus the completeness.
``--full`` stores each iteration's whole record instead, its wall-clock times left out
(``sim.report.strip_timing``), so a refactoring of the episode can be checked field by field;
``--settings`` and ``--methods`` keep only the named ones (e.g. ``registration-on``, ``tracking``).
``compare A.json B.json`` lists every iteration where two records differ and exits 1 if any does.
To compare two versions of the code, record once with each on ``PYTHONPATH`` (e.g. a ``git worktree``
of the older commit)::

    PYTHONPATH=/path/to/old python -m mua_bench.plan_identity record old.json --seeds 2
    PYTHONPATH=$PWD python -m mua_bench.plan_identity record new.json --seeds 2
    python -m mua_bench.plan_identity compare old.json new.json
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

PAPER_PRESETS = (
    "paper-process-noise",
    "paper-speed",
    "paper-mc-ablation",
    "paper-candidate-geometry",
    "paper-measurement-noise",
    "paper-measurement-noise-real",
)


def _hex(x: Any) -> str | None:
    return None if x is None else float(x).hex()


def _iteration(it: dict[str, Any]) -> dict[str, Any]:
    return {
        "chosen_pose": [_hex(v) for v in it.get("chosen_pose") or []],
        "chosen_index": it.get("chosen_index"),
        "expected_score": _hex(it.get("expected_score")),
        "completeness": _hex(it.get("completeness")),
    }


def _exact(x: Any) -> Any:
    """``x`` with every float as its exact bit pattern."""
    if isinstance(x, dict):
        return {k: _exact(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_exact(v) for v in x]
    return float(x).hex() if isinstance(x, float) else x


def record(
    presets: list[str],
    seeds: list[int],
    *,
    full: bool = False,
    settings: list[str] | None = None,
    methods: list[str] | None = None,
) -> dict[str, Any]:
    """Per run key ``preset/setting/method/seed``: the list of per-iteration records (``full``: the
    whole untimed record; ``settings``: only those settings)."""
    from sim.experiments import base_config, plan_runs
    from sim.presets import PRESETS
    from sim.report import strip_timing
    from sim.runs import run_one

    out: dict[str, Any] = {}
    for name in presets:
        exp = PRESETS[name]
        for spec in plan_runs(exp, base_config(exp), seeds=max(seeds) + 1, methods=methods):
            if spec.seed not in seeds or (settings and spec.setting not in settings):
                continue
            result = run_one(spec)
            key = f"{name}/{spec.setting}/{spec.method}/{spec.seed}"
            out[key] = [_exact(strip_timing(it)) if full else _iteration(it) for it in result.iterations]
            print(key, len(out[key]), "iterations", file=sys.stderr, flush=True)
    return out


def compare(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """One line per run missing from either record or per iteration that differs."""
    problems = [f"{k}: only in one record" for k in sorted(set(a) ^ set(b))]
    for key in sorted(set(a) & set(b)):
        if len(a[key]) != len(b[key]):
            problems.append(f"{key}: {len(a[key])} vs {len(b[key])} iterations")
        for k, (x, y) in enumerate(zip(a[key], b[key], strict=False)):
            if x != y:
                problems.append(f"{key} iteration {k}: {x} != {y}")
    return problems


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m mua_bench.plan_identity", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="run the presets and store every chosen view")
    r.add_argument("out")
    r.add_argument("--seeds", type=int, default=1, help="how many seeds (default 1)")
    r.add_argument("--first-seed", type=int, default=0, help="seeds FIRST..FIRST+N-1 (default 0)")
    r.add_argument("--presets", nargs="*", default=list(PAPER_PRESETS))
    r.add_argument("--full", action="store_true", help="whole iteration records, times left out")
    r.add_argument("--settings", nargs="*", default=None, help="only these settings (labels)")
    r.add_argument("--methods", nargs="*", default=None, help="only these methods")
    c = sub.add_parser("compare", help="list the iterations where two records differ")
    c.add_argument("a")
    c.add_argument("b")
    args = p.parse_args(argv)
    if args.cmd == "record":
        seeds = list(range(args.first_seed, args.first_seed + args.seeds))
        data = record(args.presets, seeds, full=args.full, settings=args.settings, methods=args.methods)
        with open(args.out, "w") as f:
            json.dump(data, f, indent=0, sort_keys=True)
        return 0
    with open(args.a) as fa, open(args.b) as fb:
        a, b = json.load(fa), json.load(fb)
    problems = compare(a, b)
    for line in problems:
        print(line)
    print(f"{len(a)} runs compared, {len(problems)} differences")
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
