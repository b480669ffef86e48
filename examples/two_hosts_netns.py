"""The two-host walkthrough of examples/README.md on one Linux machine: two network namespaces stand
for host A (estimator and planner) and host B (the simulated robot and drone), on a bridged LAN
10.77.0.0/24 made inside the namespaces only. Needs root (or CAP_NET_ADMIN) and iproute2.

    sudo python examples/two_hosts_netns.py --out reports/two-hosts

Runs exactly the walkthrough's commands (with ``ip netns exec`` in front), one episode, and exits with
the simulator's code; every process and namespace is removed afterwards, also on Ctrl-C.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from bridge.tools.netns import NetnsLan, netns_unavailable_reason
from bridge.tools.procs import ServiceProcess, bridge_command

ESTIMATOR_PORT, PLANNER_PORT = 7460, 7461


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("reports/two-hosts"), help="report folder (on host B)")
    p.add_argument("--config", default=None, metavar="FILE.toml", help="one config for all services")
    p.add_argument("--seed", type=int, default=0, help="episode seed")
    p.add_argument("--timeout-s", type=float, default=300.0, help="give up on the episode after this long")
    args = p.parse_args(argv)
    reason = netns_unavailable_reason()
    if reason:
        print(f"two_hosts_netns: {reason}", file=sys.stderr)
        return 2
    cfg = ["--config", args.config] if args.config else []
    out = ["--out", str(args.out)]
    lan = NetnsLan(2, tag=f"muaex{os.getpid()}").up()
    a, b = lan.address(0), lan.address(1)
    logs = args.out / "logs"
    host_a, host_b = lan.exec_prefix(0), lan.exec_prefix(1)
    e_local, e_a, p_a = (
        f"tcp/127.0.0.1:{ESTIMATOR_PORT}",
        f"tcp/{a}:{ESTIMATOR_PORT}",
        f"tcp/{a}:{PLANNER_PORT}",
    )
    commands = {  # the walkthrough's commands: name -> (host, argv)
        "estimator": (host_a, ["estimator", "--listen", f"tcp/0.0.0.0:{ESTIMATOR_PORT}", *cfg]),
        "planner": (
            host_a,
            ["planner", "--listen", f"tcp/0.0.0.0:{PLANNER_PORT}", "--connect", e_local, *cfg],
        ),
        "sim": (host_b, ["sim", "--connect", e_a, "--connect", p_a, "--seed", str(args.seed), *out, *cfg]),
    }
    procs = [
        ServiceProcess(name, bridge_command(*argv), logs / f"{name}.log", prefix=host)
        for name, (host, argv) in commands.items()
    ]
    try:
        for proc in procs:
            proc.start()
        code = procs[-1].wait(args.timeout_s)
        print(f"two_hosts_netns: host A {a}, host B {b}; simulator exit code {code}; report in {args.out}")
        if code != 0:
            print(procs[-1].log_text(3000), file=sys.stderr)
        return 1 if code is None else code
    finally:
        for proc in reversed(procs):
            proc.stop(5.0)
        lan.down()


if __name__ == "__main__":
    sys.exit(main())
