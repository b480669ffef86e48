"""What every ``mua-nbv`` command shares: known errors, signals, and the shared config file.

- ``known_error(exc)``: the project's own exceptions (each package's base, ``ConfigFileError``, and
  ``OSError`` for user-given paths) end a command with one line on stderr and exit code 2; anything
  else is a bug and keeps its traceback.
- Signals: by default SIGTERM unwinds like Ctrl-C (``KeyboardInterrupt``, exit 130), so every
  ``with`` block of a one-shot command closes; a service loop instead polls the event of
  ``stop_on_signals`` and returns cleanly.
- ``load_tables``: one TOML file may configure every command; each reads its own tables, and a table
  no command knows (a misspelt ``[estimatr]``) is an error naming it.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import sys
import threading
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

#: (module, class) of each package's exception base; only loaded modules are consulted (a package
#: that was never imported raised nothing, and a service must not import the simulator to find out).
ERROR_BASES: tuple[tuple[str, str], ...] = (
    ("bridge.errors", "BridgeError"),
    ("mua_config.loader", "ConfigFileError"),
    ("mua_config.extras", "MissingExtraError"),
    ("estimator.errors", "EstimatorError"),
    ("mapping.errors", "MappingError"),
    ("planner.errors", "PlannerError"),
    ("sim.errors", "SimError"),
)

#: Tables of a shared config file, by what reads them. The simulator's are the fields of
#: ``sim.settings.SystemConfig`` (a test keeps the two equal); listed here so that a service can check
#: a file without importing the simulator.
SIM_TABLES = (
    "sim", "episode", "trajectory", "measurement", "camera", "estimator", "map", "planner", "registration",
)
SERVICE_TABLES = ("estimator_node", "planner_node", "zenoh", "ros")
EXPERIMENT_TABLES = ("experiment",)
KNOWN_TABLES = (*SIM_TABLES, *SERVICE_TABLES, *EXPERIMENT_TABLES)

EXIT_KNOWN_ERROR = 2
EXIT_INTERRUPTED = 130


def known_error(exc: BaseException) -> bool:
    """True for the project's own errors (one line to the user), False for a bug."""
    if isinstance(exc, OSError):
        return True
    for module_name, cls_name in ERROR_BASES:
        module = sys.modules.get(module_name)
        if module is not None and isinstance(exc, getattr(module, cls_name)):
            return True
    return False


def one_line(exc: BaseException) -> str:
    """The message of ``exc`` on one line."""
    return " ".join(str(exc).split()) or type(exc).__name__


def run_command(name: str, run: Any, args: Any) -> int:
    """Run one command's ``run(args)``: known errors -> one line + exit 2, Ctrl-C/SIGTERM -> 130."""
    previous = _interrupt_on_sigterm()
    try:
        return int(run(args) or 0)
    except KeyboardInterrupt:
        print(f"mua-nbv {name}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:
        if not known_error(exc):
            raise
        print(f"mua-nbv {name}: {one_line(exc)}", file=sys.stderr)
        return EXIT_KNOWN_ERROR
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _raise_interrupt(signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


def _interrupt_on_sigterm() -> Any:
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, _raise_interrupt)


@contextlib.contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """An event set by SIGINT / SIGTERM while the block runs (a service loop polls it and exits cleanly).

    The previous handlers are restored afterwards. Must be used from the main thread.
    """
    stop = threading.Event()

    def _handler(signum: int, _frame: object) -> None:
        log.info("signal %d: stopping", signum)
        stop.set()

    previous = {sig: signal.signal(sig, _handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def load_tables(path: str | Path | None) -> dict[str, Any]:
    """The tables of a shared config file (``{}`` without one); unknown top-level names are an error."""
    from mua_config import ConfigFileError, load_toml

    if not path:
        return {}
    data = load_toml(path)
    for name in data:
        if name not in KNOWN_TABLES:
            raise ConfigFileError(f"{path}: unknown table [{name}] (known: {', '.join(KNOWN_TABLES)})")
    return data


def table(data: Mapping[str, Any], name: str, path: str | Path | None = None) -> dict[str, Any]:
    """The table ``name`` of ``data`` (``{}`` when absent); a non-table value is an error naming it."""
    from mua_config import ConfigFileError

    value = data.get(name, {})
    if not isinstance(value, Mapping):
        raise ConfigFileError(f"{path or 'config'}: [{name}] must be a table, got {value!r}")
    return dict(value)
