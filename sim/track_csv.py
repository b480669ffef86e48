"""A recorded planar track as the object's trajectory: ``trajectory.kind = "csv"``, ``csv_path``.

File format (UTF-8 text, comma separated, one pose per row)::

    t,x,y,yaw          <- optional header; if present it must be exactly t,x,y or t,x,y,yaw
    0.0,0.00,0.00,0.0
    0.5,0.25,0.01,0.04
    ...

``t`` in seconds (any origin; strictly increasing), ``x``, ``y`` in metres in the world frame (used
as they are: the object is where the file says), ``yaw`` in radians (optional, for every row or for
none). Blank lines and lines starting with ``#`` are skipped. At least two rows.

Between rows the position is linear in time and the velocity is the row-to-row chord (constant per
interval); ``yaw`` is interpolated along the shorter arc. Without ``yaw`` the heading is that of the
velocity, as for every other family: below ``MIN_SPEED_MPS`` (0.05 m/s) the heading of the last
faster interval is kept (before the first one: the first faster interval's).

Time: the first row is the start of the episode's time range (``episode_time_range``: the earliest
bootstrap fix less two steps of margin), so the object's pose at the first plan (episode t = 0) is
the file's at ``t_first + (bootstrap_measurements + 2) × dt_s``; the file must last the whole range,
``(bootstrap_measurements + iterations + 4) × dt_s`` (17 s with the defaults). Outside the file the
object stands at the end row.

A malformed file is a one-line ``TrackFileError`` naming the file and line.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mapping.geometry import wrap_angle
from sim.errors import SimConfigError
from sim.motions import MIN_SPEED_MPS

HEADERS = (("t", "x", "y"), ("t", "x", "y", "yaw"))


class TrackFileError(SimConfigError):
    """A track file that cannot be read: ``PATH:LINE: reason`` on one line."""


def _rows(path: Path) -> tuple[list[tuple[int, list[str]]], int]:
    """(numbered data rows, number of columns) of ``path``; the header is checked and dropped."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else type(exc).__name__
        raise TrackFileError(f"{path}: cannot read the track file ({reason})") from None
    rows = [
        (n, [c.strip() for c in line.split(",")])
        for n, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not rows:
        raise TrackFileError(f"{path}: no rows (expected t,x,y[,yaw])")
    n, first = rows[0]
    try:
        float(first[0])
    except ValueError:
        if tuple(c.lower() for c in first) not in HEADERS:
            got = ",".join(first)
            raise TrackFileError(f"{path}:{n}: header must be t,x,y or t,x,y,yaw, got {got!r}") from None
        rows = rows[1:]
        columns = len(first)
    else:
        columns = len(first)
        if columns not in (3, 4):
            raise TrackFileError(f"{path}:{n}: expected 3 or 4 columns (t,x,y[,yaw]), got {columns}")
    return rows, columns


def read_track(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """``(t_s (N,), xy_m (N, 2), yaw_rad (N,) or None)`` of a track file; ``TrackFileError`` if malformed."""
    p = Path(path).expanduser()
    rows, columns = _rows(p)
    names = HEADERS[columns - 3]
    values = np.empty((len(rows), columns))
    for k, (n, cells) in enumerate(rows):
        if len(cells) != columns:
            raise TrackFileError(f"{p}:{n}: expected {columns} columns ({','.join(names)}), got {len(cells)}")
        for j, cell in enumerate(cells):
            try:
                v = float(cell)
            except ValueError:
                raise TrackFileError(f"{p}:{n}: {names[j]} is not a number: {cell!r}") from None
            if not math.isfinite(v):
                raise TrackFileError(f"{p}:{n}: {names[j]} is not finite: {cell!r}")
            values[k, j] = v
        if k > 0 and values[k, 0] <= values[k - 1, 0]:
            now, before = float(values[k, 0]), float(values[k - 1, 0])
            raise TrackFileError(f"{p}:{n}: t must increase ({now!r} after {before!r})")
    if len(rows) < 2:
        raise TrackFileError(f"{p}: needs at least 2 rows, got {len(rows)}")
    return values[:, 0], values[:, 1:3], (values[:, 3] if columns == 4 else None)


def _segment_headings(xy: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Heading of each interval's chord (N-1,), the previous one kept below ``MIN_SPEED_MPS``."""
    d = np.diff(xy, axis=0)
    fast = np.hypot(d[:, 0], d[:, 1]) / dt >= MIN_SPEED_MPS
    out = np.arctan2(d[:, 1], d[:, 0])
    first = int(np.argmax(fast)) if fast.any() else -1
    held = float(out[first]) if first >= 0 else 0.0
    for i in range(len(out)):
        if fast[i]:
            held = float(out[i])
        out[i] = held
    return out


class CsvTrack:
    """A track file's poses as a ``Trajectory``; episode time ``t`` is file time
    ``t - t_origin_s + t_first`` (module docstring)."""

    kind = "csv"

    def __init__(
        self,
        t_s: np.ndarray,
        xy_m: np.ndarray,
        yaw_rad: np.ndarray | None,
        t_origin_s: float,
        source: str = "",
    ) -> None:
        self.source = source
        self._t = np.asarray(t_s, dtype=float) - float(t_s[0]) + float(t_origin_s)
        self._xy = np.asarray(xy_m, dtype=float)
        dt = np.diff(self._t)
        self._v = np.diff(self._xy, axis=0) / dt[:, None]
        self._yaw = None if yaw_rad is None else np.asarray(yaw_rad, dtype=float)
        self._seg_yaw = _segment_headings(self._xy, dt)

    @property
    def t_range_s(self) -> tuple[float, float]:
        return float(self._t[0]), float(self._t[-1])

    def state(self, t_s: float) -> np.ndarray:
        """(x_m, y_m, vx_mps, vy_mps, yaw_rad) at ``t_s``, shape (5,)."""
        t, n = float(t_s), len(self._t)
        if t <= self._t[0] or t >= self._t[-1]:
            k = 0 if t <= self._t[0] else n - 1
            yaw = float(self._yaw[k]) if self._yaw is not None else float(self._seg_yaw[min(k, n - 2)])
            return np.array([self._xy[k, 0], self._xy[k, 1], 0.0, 0.0, yaw])
        i = int(np.searchsorted(self._t, t, side="right")) - 1
        s = (t - self._t[i]) / (self._t[i + 1] - self._t[i])
        p = (1.0 - s) * self._xy[i] + s * self._xy[i + 1]
        if self._yaw is not None:
            yaw = float(wrap_angle(self._yaw[i] + s * wrap_angle(self._yaw[i + 1] - self._yaw[i])))
        else:
            yaw = float(self._seg_yaw[i])
        return np.array([p[0], p[1], self._v[i, 0], self._v[i, 1], yaw])


def load_track(path: str | Path, t_range_s: tuple[float, float]) -> CsvTrack:
    """The track of ``path`` on the episode range ``t_range_s`` (it must last that long)."""
    t, xy, yaw = read_track(path)
    need, have = t_range_s[1] - t_range_s[0], float(t[-1] - t[0])
    if have < need:
        raise TrackFileError(
            f"{path}: the track lasts {have:g} s (t {t[0]:g} to {t[-1]:g}) but the episode needs {need:g} s "
            "((bootstrap_measurements + iterations + 4) x dt_s)"
        )
    return CsvTrack(t, xy, yaw, t_range_s[0], str(path))


def write_track(path: str | Path, states: Sequence[np.ndarray] | np.ndarray, t_s: Sequence[float]) -> Path:
    """Write ``t,x,y,yaw`` rows (with the header) of ``states`` (N, 5) at times ``t_s`` (N,); floats
    in ``repr`` so a read gives back the same numbers."""
    p = Path(path)
    lines = ["t,x,y,yaw"]
    for t, s in zip(t_s, states, strict=True):
        lines.append(f"{float(t)!r},{float(s[0])!r},{float(s[1])!r},{float(s[4])!r}")
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return p
