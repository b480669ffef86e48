"""A live 3-D view of an episode (rerun), or a do-nothing object when off, so no loop branches on it.

``--viewer spawn`` opens a rerun viewer, ``--viewer connect ADDR`` streams to a running one (its gRPC
address, e.g. ``rerun+http://127.0.0.1:9876/proxy``), ``--viewer save FILE.rrd`` writes a file to open
later (``rerun FILE.rrd``). rerun is imported only when a viewer is asked for (the ``viewer`` extra).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from bridge.viewer.spec import KINDS, ViewerSpec

__all__ = ["KINDS", "NullViewer", "ViewerSpec", "add_viewer_argument", "make_viewer"]


def add_viewer_argument(parser: argparse.ArgumentParser) -> None:
    """``--viewer spawn | connect ADDR | save FILE.rrd`` (and ``--viewer-recording ID``)."""
    parser.add_argument(
        "--viewer",
        nargs="+",
        metavar="MODE",
        help="a live 3-D view (rerun): spawn | connect ADDR | save FILE.rrd (default: none)",
    )
    parser.add_argument(
        "--viewer-recording",
        metavar="ID",
        help="rerun recording id (processes giving the same id show as one recording)",
    )


class NullViewer:
    """The viewer when off: accepts every call and does nothing."""

    enabled = False

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return _nothing

    def close(self) -> None:
        pass


def _nothing(*args: Any, **kwargs: Any) -> None:
    return None


def make_viewer(spec: ViewerSpec, app_id: str = "mua-nbv", recording_id: str | None = None) -> Any:
    """A ``RerunViewer`` for the spec, or a ``NullViewer`` when it is off."""
    if spec.kind == "off":
        return NullViewer()
    from bridge.viewer.rerun_viewer import RerunViewer

    if spec.kind == "save":
        Path(spec.target).parent.mkdir(parents=True, exist_ok=True)
    return RerunViewer(spec, app_id=app_id, recording_id=recording_id)
