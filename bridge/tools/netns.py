"""A small LAN of Linux network namespaces ("separate hosts" for system tests and the system benchmark).

One switch namespace holds a bridge ``br0``; each host namespace gets a veth pair whose host end
``eth0`` carries ``10.77.0.<i>/24`` and whose other end is enslaved to the bridge. Every link and
address is created inside the namespaces made here (never in the root namespace); deleting the
namespaces removes all of it.

``add_direct_link(i, j)`` adds a point-to-point veth pair between two hosts on a subnet of its own
(``10.78.<n>.0/24``, host i ``.1``, host j ``.2``), so one path (say a position source to the
estimator) can be cut while every other stays up.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Sequence

SUBNET = "10.77.0"
DIRECT_SUBNET = "10.78"


def _ip(*args: str, netns: str | None = None, check: bool = True) -> subprocess.CompletedProcess[str]:
    cmd = ["ip", *(["netns", "exec", netns, "ip"] if netns else []), *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=10, check=check)


def netns_unavailable_reason() -> str | None:
    """None if this process may create network namespaces, else why not (for a skip message)."""
    if shutil.which("ip") is None:
        return "the `ip` tool (iproute2) is not installed"
    probe = f"muaprobe{os.getpid()}"
    try:
        out = _ip("netns", "add", probe, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"`ip netns add` failed to run: {exc}"
    if out.returncode != 0:
        return f"`ip netns add` is not permitted here: {out.stderr.strip()[:200]}"
    _ip("netns", "del", probe, check=False)
    return None


class NetnsLan:
    """Namespaces ``{tag}h0..h{n-1}`` on one bridged LAN; ``address(i)`` is host i's IPv4 address."""

    def __init__(self, n_hosts: int, tag: str | None = None) -> None:
        self.tag = tag or f"muat{os.getpid()}"
        self.hosts = [f"{self.tag}h{i}" for i in range(n_hosts)]
        self.switch = f"{self.tag}sw"
        self._made: list[str] = []
        self._direct: dict[tuple[int, int], tuple[str, str]] = {}

    def address(self, i: int) -> str:
        return f"{SUBNET}.{i + 1}"

    def exec_prefix(self, i: int) -> list[str]:
        """Command prefix that runs a program inside host ``i``'s namespace."""
        return ["ip", "netns", "exec", self.hosts[i]]

    def up(self) -> NetnsLan:
        self.down()  # leftovers of a crashed earlier run with the same tag
        try:
            for ns in (self.switch, *self.hosts):
                _ip("netns", "add", ns)
                self._made.append(ns)
                _ip("link", "set", "lo", "up", netns=ns)
            _ip("link", "add", "br0", "type", "bridge", netns=self.switch)
            _ip("link", "set", "br0", "up", netns=self.switch)
            for i, ns in enumerate(self.hosts):
                port = f"p{i}"
                # Both veth ends are born inside our namespaces: made in the host, peer moved to the switch.
                _ip(
                    "link",
                    "add",
                    "eth0",
                    "type",
                    "veth",
                    "peer",
                    "name",
                    port,
                    "netns",
                    self.switch,
                    netns=ns,
                )
                _ip("addr", "add", f"{self.address(i)}/24", "dev", "eth0", netns=ns)
                _ip("link", "set", "eth0", "up", netns=ns)
                _ip("link", "set", port, "master", "br0", netns=self.switch)
                _ip("link", "set", port, "up", netns=self.switch)
        except subprocess.CalledProcessError as exc:
            self.down()
            raise RuntimeError(
                f"could not build the namespace LAN: {' '.join(exc.cmd)}: {exc.stderr.strip()}"
            ) from exc
        return self

    def down(self) -> None:
        existing = set(_ip("netns", "list", check=False).stdout.split())
        for ns in (*self.hosts, self.switch):
            if ns in existing or ns in self._made:
                _ip("netns", "del", ns, check=False)
        self._made.clear()
        self._direct.clear()

    def add_direct_link(self, i: int, j: int) -> tuple[str, str]:
        """A veth pair between hosts ``i`` and ``j`` (``to{j}`` in i, ``to{i}`` in j) on a subnet of its
        own; returns the addresses ``(of i, of j)``. Call after ``up``; ``down`` removes it with the hosts."""
        if i == j or (i, j) in self._direct or (j, i) in self._direct:
            raise ValueError(f"hosts {i} and {j}: already linked directly, or the same host")
        n = len(self._direct)
        a_i, a_j = f"{DIRECT_SUBNET}.{n}.1", f"{DIRECT_SUBNET}.{n}.2"
        try:
            peer = ("peer", "name", f"to{i}", "netns", self.hosts[j])
            _ip("link", "add", f"to{j}", "type", "veth", *peer, netns=self.hosts[i])
            for host, dev, addr in ((i, f"to{j}", a_i), (j, f"to{i}", a_j)):
                _ip("addr", "add", f"{addr}/24", "dev", dev, netns=self.hosts[host])
                _ip("link", "set", dev, "up", netns=self.hosts[host])
        except subprocess.CalledProcessError as exc:
            raise RuntimeError(
                f"could not link hosts {i} and {j}: {' '.join(exc.cmd)}: {exc.stderr.strip()}"
            ) from exc
        self._direct[(i, j)] = (a_i, a_j)
        return a_i, a_j

    def direct_address(self, i: int, j: int) -> tuple[str, str]:
        """The addresses ``(of i, of j)`` on the direct link between hosts ``i`` and ``j``."""
        if (i, j) in self._direct:
            return self._direct[(i, j)]
        a_j, a_i = self._direct[(j, i)]
        return a_i, a_j

    def set_direct_link(self, i: int, j: int, up: bool) -> None:
        """Bring host ``i``'s end of its direct link to host ``j`` up or down (the peer sees carrier loss:
        no FIN, no RST; only the session lease can tell)."""
        _ip("link", "set", f"to{j}", "up" if up else "down", netns=self.hosts[i])

    def set_link(self, i: int, up: bool) -> None:
        """Bring host ``i``'s LAN interface up or down (a dead link: no FIN, no RST reaches anyone)."""
        _ip("link", "set", "eth0", "up" if up else "down", netns=self.hosts[i])

    def run_in(
        self, i: int, argv: Sequence[str], timeout_s: float = 30.0
    ) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [*self.exec_prefix(i), *argv], capture_output=True, text=True, timeout=timeout_s
        )
