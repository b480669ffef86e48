"""``mua-nbv demo``: the closed loop over Zenoh on loopback (three processes), one episode, a report."""

from __future__ import annotations

import argparse

HELP = "run estimator, planner and simulator as three processes over Zenoh on loopback; write a report"
DESCRIPTION = (
    "Starts `mua-nbv estimator`, `mua-nbv planner` and `mua-nbv sim` as subprocesses talking over Zenoh "
    "on loopback (explicit endpoints on free ports, multicast scouting and shared memory off), runs one "
    "episode with the default settings (or --config), shows its progress, writes the report folder "
    "(completeness plot, PLY reconstruction, results.json; service logs in OUT/logs) and stops every "
    "process it started, also on Ctrl-C or failure."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="reports/demo", help="report folder")
    parser.add_argument("--seed", type=int, default=0, help="episode seed")
    parser.add_argument(
        "--config",
        default=None,
        metavar="FILE.toml",
        help="one TOML file for all three services (each reads its own tables)",
    )
    parser.add_argument("--host", default="127.0.0.1", help="loopback address the services listen on")
    parser.add_argument("--timeout-s", type=float, default=110.0, help="give up after this long (s)")
    parser.add_argument("--prefix", default="mua", help="key-expression prefix")
    parser.add_argument(
        "--step-period-s",
        type=float,
        default=0.0,
        help="minimum wall time per planning step (s; 0: as fast as possible), to watch it in robot time",
    )
    parser.add_argument(
        "--record",
        metavar="FILE.mcap",
        default=None,
        help="record the session as ROS 2 MCAP (in the simulator)",
    )
    parser.add_argument(
        "--viewer",
        nargs="+",
        metavar="MODE",
        help="the simulator's live 3-D view (rerun): spawn | connect ADDR | save FILE.rrd",
    )


def run(args: argparse.Namespace) -> int:
    import sys
    from pathlib import Path

    from bridge.tools.demo import DemoConfig, run_demo
    from bridge.viewer import ViewerSpec

    sim_args = ["--step-period-s", repr(args.step_period_s)] if args.step_period_s > 0 else []
    sim_args += ViewerSpec.parse(args.viewer).as_args()
    sim_args += ["--record", args.record] if args.record else []

    cfg = DemoConfig(
        out_dir=Path(args.out),
        seed=args.seed,
        host=args.host,
        timeout_s=args.timeout_s,
        config_path=Path(args.config) if args.config else None,
        verbose=args.verbose,
        prefix=args.prefix,
        extra_sim_args=tuple(sim_args),
    )
    print(
        f"mua-nbv demo: estimator, planner and simulator over Zenoh on {args.host}; report in {args.out}",
        flush=True,
    )
    outcome = run_demo(cfg, echo=lambda line: print(line, flush=True))
    stream = sys.stdout if outcome.returncode == 0 else sys.stderr
    print(f"mua-nbv demo: {outcome.message}", file=stream, flush=True)
    if outcome.returncode != 0:
        print(f"mua-nbv demo: service logs in {Path(args.out) / 'logs'}", file=sys.stderr)
    return outcome.returncode
