"""Load for the system tests: a CPU hog on every core, and SIGSTOP/SIGCONT bursts that make a process slow.

Both are bounded twice: by their own time limit (a hog process ends by itself after ``max_s`` even if
nobody stops it; a burst thread stops after ``bursts`` bursts) and by the fixture's teardown (every hog
process killed, every stopped process continued), whatever the test did.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import pytest

# A busy loop that ends by itself: a hog left behind by a crashed test run cannot outlive its bound.
_HOG = (
    "import sys, time\nend = time.monotonic() + float(sys.argv[1])\nwhile time.monotonic() < end:\n    pass\n"
)


@dataclass
class CpuHog:
    """One busy process per core (``os.cpu_count()``), each ending by itself after ``max_s``."""

    max_s: float = 300.0
    procs: list[subprocess.Popen[bytes]] = field(default_factory=list)

    def start(self, n: int | None = None) -> CpuHog:
        for _ in range(n or os.cpu_count() or 1):
            self.procs.append(
                subprocess.Popen(
                    [sys.executable, "-c", _HOG, str(self.max_s)],
                    stdin=subprocess.DEVNULL,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
        return self

    def running(self) -> int:
        return sum(1 for p in self.procs if p.poll() is None)

    def stop(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
        for p in self.procs:
            p.wait(timeout=10)
        self.procs.clear()


@dataclass
class Slowdown:
    """SIGSTOP ``pid`` for ``stop_s``, let it run ``run_s``, ``bursts`` times, in a thread; ``join`` waits."""

    pid: int
    stop_s: float
    run_s: float
    bursts: int
    done: int = 0
    _halt: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def start(self) -> Slowdown:
        self._thread = threading.Thread(target=self._run, name=f"slowdown-{self.pid}", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        for _ in range(self.bursts):
            if self._halt.is_set() or not _signal(self.pid, signal.SIGSTOP):
                return
            self._halt.wait(self.stop_s)
            _signal(self.pid, signal.SIGCONT)  # always, even when halted: never leave a process stopped
            self.done += 1
            if self._halt.wait(self.run_s):
                return

    def join(self, timeout_s: float | None = None) -> None:
        if self._thread is not None:
            bound = self.bursts * (self.stop_s + self.run_s) + 5.0
            self._thread.join(bound if timeout_s is None else timeout_s)

    def halt(self) -> None:
        self._halt.set()
        self.join(5.0)
        _signal(self.pid, signal.SIGCONT)


def _signal(pid: int, sig: signal.Signals) -> bool:
    try:
        os.kill(pid, sig)
    except ProcessLookupError:
        return False
    return True


@pytest.fixture
def cpu_hog() -> Iterator[CpuHog]:
    """A busy process on every core for the test's duration (each bounded to 300 s)."""
    hog = CpuHog().start()
    try:
        yield hog
    finally:
        hog.stop()


@pytest.fixture
def slow() -> Iterator[Callable[..., Slowdown]]:
    """``slow(pid, stop_s=0.3, run_s=0.3, bursts=5)`` starts SIGSTOP/SIGCONT bursts on ``pid`` (bounded);
    every one still running is halted, and its process continued, at teardown."""
    made: list[Slowdown] = []

    def make(pid: int, stop_s: float = 0.3, run_s: float = 0.3, bursts: int = 5) -> Slowdown:
        s = Slowdown(pid, stop_s, run_s, bursts).start()
        made.append(s)
        return s

    try:
        yield make
    finally:
        for s in made:
            s.halt()
