"""Spawn and stop service processes (``python -m bridge <command> ...``) for the demo and system tests.

Children are real subprocesses started with ``exec`` (never a fork of a process holding a Zenoh
session, which does not survive fork). Each child gets its own process group so a stop (or a Ctrl-C in
the parent's terminal) is delivered exactly once, by us: SIGTERM first (the nodes shut down cleanly),
SIGKILL if it does not exit in time. Output goes to a log file per child so a failure can be shown.

Nobody picks a port for a service: a service is started with ``--listen tcp/HOST:0 --ready-file F``,
binds a free port itself and writes what it got to ``F``; ``wait_ready`` reads it (or fails at once
with the service's log when it exits first).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO, Any

log = logging.getLogger(__name__)


class ServiceStartError(RuntimeError):
    """A service exited, or did not report its endpoints in time; the message carries its log tail."""


def tcp_endpoint(host: str, port: int) -> str:
    """Zenoh endpoint string, e.g. ``tcp/127.0.0.1:7460``."""
    return f"tcp/{host}:{port}"


def bridge_command(*args: str) -> list[str]:
    """``[python, -m, bridge, *args]`` with this interpreter (works without the console script on PATH)."""
    return [sys.executable, "-m", "bridge", *args]


class ServiceProcess:
    """One child process with its own process group and log file.

    ``prefix`` is prepended to the command (e.g. ``ip netns exec ns1``) so the same helper starts a
    service inside a network namespace.
    """

    def __init__(
        self,
        name: str,
        argv: Sequence[str],
        log_path: Path,
        *,
        prefix: Sequence[str] = (),
        env: dict[str, str] | None = None,
        cwd: Path | None = None,
        ready_file: Path | None = None,
    ) -> None:
        self.name = name
        self.argv = [*prefix, *argv]
        self.ready_file = None if ready_file is None else Path(ready_file)
        if self.ready_file is not None:
            self.argv += ["--ready-file", str(self.ready_file)]
        self.endpoints: list[str] = []
        self.log_path = Path(log_path)
        self.env = env
        self.cwd = cwd
        self.proc: subprocess.Popen[bytes] | None = None
        self._log_file: IO[bytes] | None = None

    def start(self) -> ServiceProcess:
        """Start (or restart after it ended) the child; appends to the same log file."""
        if self.running():
            raise RuntimeError(f"{self.name} is already running (pid {self.pid})")
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._close_log()
        if self.ready_file is not None:
            self.ready_file.unlink(missing_ok=True)  # a restart reports afresh
        self.endpoints = []
        self._log_file = open(self.log_path, "ab")  # owned until stop()
        env = dict(os.environ if self.env is None else self.env)
        # Unbuffered so the log shows progress lines as they happen (tests read them).
        env.setdefault("PYTHONUNBUFFERED", "1")
        self.proc = subprocess.Popen(
            self.argv,
            stdout=self._log_file,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            cwd=self.cwd,
            start_new_session=True,
        )
        log.info("started %s (pid %d): %s", self.name, self.proc.pid, " ".join(self.argv))
        return self

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def returncode(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def wait(self, timeout_s: float) -> int | None:
        """Exit code, or None if still running after ``timeout_s``."""
        if self.proc is None:
            return None
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def wait_ready(self, timeout_s: float = 30.0, poll_s: float = 0.05) -> list[str]:
        """The endpoints the service reports it listens on (its ``--ready-file``), once it has written them.

        Raises ``ServiceStartError`` with the service's log tail as soon as it exits, or at the timeout.
        """
        if self.ready_file is None:
            raise ValueError(f"{self.name} was started without a ready file")
        deadline = time.monotonic() + timeout_s
        while True:
            doc = self._read_ready()
            if doc is not None:
                self.endpoints = [str(ep) for ep in doc.get("listen", [])]
                return list(self.endpoints)
            if not self.running():
                raise ServiceStartError(
                    f"{self.name} exited with code {self.returncode()} before it was ready; its log:\n"
                    f"{self.log_text(3000)}"
                )
            if time.monotonic() >= deadline:
                raise ServiceStartError(
                    f"{self.name} did not report its endpoints within {timeout_s:.0f} s; its log:\n"
                    f"{self.log_text(3000)}"
                )
            time.sleep(poll_s)

    def _read_ready(self) -> dict[str, Any] | None:
        assert self.ready_file is not None
        try:
            doc = json.loads(self.ready_file.read_text())
        except (FileNotFoundError, ValueError):
            return None
        return doc if isinstance(doc, dict) else None

    def kill9(self) -> None:
        """SIGKILL the child (a crash, for fault tests) and reap it."""
        if self.proc is not None and self.proc.poll() is None:
            self._signal_group(signal.SIGKILL)
            self.proc.wait(timeout=10)

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGTERM, wait up to ``timeout_s``, then SIGKILL. Returns the exit code. Idempotent."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self._signal_group(signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                log.warning("%s did not stop within %.1f s after SIGTERM; killing it", self.name, timeout_s)
                self._signal_group(signal.SIGKILL)
                self.proc.wait(timeout=10)
        self._close_log()
        return self.proc.returncode

    def log_text(self, tail_chars: int | None = None) -> str:
        """The child's output so far (the last ``tail_chars`` characters if given)."""
        try:
            text = self.log_path.read_text(errors="replace")
        except FileNotFoundError:
            return ""
        return text if tail_chars is None else text[-tail_chars:]

    def _signal_group(self, sig: signal.Signals) -> None:
        assert self.proc is not None
        with contextlib.suppress(ProcessLookupError, PermissionError):
            # The child leads its own group (start_new_session); signal the group so that a wrapper
            # like `ip netns exec` and the service behind it both get it.
            os.killpg(self.proc.pid, sig)

    def _close_log(self) -> None:
        if self._log_file is not None:
            self._log_file.close()
            self._log_file = None


@contextlib.contextmanager
def running(*procs: ServiceProcess, stop_timeout_s: float = 5.0) -> Iterator[tuple[ServiceProcess, ...]]:
    """Start every process; stop every one of them on exit, whatever happened (also Ctrl-C)."""
    started: list[ServiceProcess] = []
    try:
        for p in procs:
            started.append(p.start())
        yield procs
    finally:
        for p in reversed(procs):
            p.stop(stop_timeout_s)


def wait_for_log(proc: ServiceProcess, needle: str, timeout_s: float, poll_s: float = 0.05) -> bool:
    """True once ``needle`` appears in the child's log; False on timeout or if the child exits first."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if needle in proc.log_text():
            return True
        if not proc.running():
            return needle in proc.log_text()
        time.sleep(poll_s)
    return False
