"""Optional extras of the ``mua-nbv`` package: one check, made before any work starts, and one line.

A command that needs an extra (the rerun viewer, the Dask executor, the benchmark competitors) calls
``require_extra(name, why)`` first; a missing module ends the command with ``MissingExtraError``: one
line naming the extra and the install command that works for an installed package as well as for a
source checkout (``pip install 'mua-nbv[viewer]'``, never ``-e .``). Standard library only, so every
package may use it.
"""

from __future__ import annotations

import importlib.util
import sys

#: extra -> the top-level modules it provides (kept in step with pyproject.toml's optional-dependencies)
EXTRAS: dict[str, tuple[str, ...]] = {
    "viewer": ("rerun",),
    "dask": ("distributed", "dask"),
    "bench": ("octomap", "sklearn"),
    "ros": ("rclpy",),
}


class MissingExtraError(ImportError):
    """An optional extra a command needs is not installed (a one-line message with the install hint)."""


def install_hint(extra: str) -> str:
    """The command that installs ``extra`` (quoted for the shell)."""
    return f"pip install 'mua-nbv[{extra}]'"


def missing_modules(extra: str) -> list[str]:
    """The modules of ``extra`` that cannot be imported here (empty: the extra is installed)."""
    if extra not in EXTRAS:
        raise KeyError(f"unknown extra {extra!r} (known: {', '.join(EXTRAS)})")
    return [name for name in EXTRAS[extra] if not _importable(name)]


def require_extra(extra: str, why: str) -> None:
    """Raise ``MissingExtraError`` unless every module of ``extra`` can be imported.

    ``why`` says what asked for it (``"--viewer"``); the message reads
    ``--viewer needs the viewer extra (no module rerun): pip install 'mua-nbv[viewer]'``.
    """
    missing = missing_modules(extra)
    if missing:
        raise MissingExtraError(
            f"{why} needs the {extra} extra (no module {', '.join(missing)}): {install_hint(extra)}"
        )


def _importable(name: str) -> bool:
    # a module set to None in sys.modules is blocked (the import would fail); find_spec would raise
    if name in sys.modules:
        return sys.modules[name] is not None
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):
        return False
