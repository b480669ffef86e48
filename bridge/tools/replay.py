"""A drone-like position source: replay rows ``t, x, y[, sigma]`` of a CSV file over Zenoh.

``read_rows`` parses strictly but never gives up on a file: a malformed line (wrong field count, not a
number, NaN/inf, sigma <= 0, time going backwards) is skipped with its line number and reason, and the
caller reports them at the end. An optional header line names the columns (``t,x,y[,sigma]`` in any
order); ``#`` starts a comment. ``replay`` publishes the rows as JSON (or ROS 2 CDR PointStamped) at the
source's pace (``rate=1``), a multiple of it, or as fast as possible (``rate=None``) through an
advanced publisher (``bridge.clients.position_source``: a cache of at least 10 s of rows, heartbeat miss
detection), blocking on congestion rather than dropping. It waits (bounded) for a subscriber first,
and afterwards reads the estimators' status counters for its target until they have received every row
(bounded), keeping its cache available meanwhile, so the report says what the estimator accepted and
rejected, not only what was sent.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import queue
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bridge.clients.position_source import PositionSource
from bridge.errors import BridgeError
from bridge.net.history import cache_samples
from bridge.tools.reach import connected_nodes
from bridge.wire import codecs
from bridge.wire.keys import Keys

log = logging.getLogger(__name__)

_COLUMNS = ("t", "x", "y", "sigma")


@dataclass(frozen=True)
class Row:
    """One measurement of the file (line number kept for messages)."""

    line: int
    t: float
    x: float
    y: float
    sigma: float | None = None


@dataclass(frozen=True)
class Skipped:
    """A line that was not replayed, and why."""

    line: int
    reason: str


@dataclass(frozen=True)
class EstimatorAck:
    """What one estimator reports for the replayed target (its status counters)."""

    node_id: str
    received: int
    accepted: int
    rejected: dict[str, int]
    dropped: int = 0


@dataclass
class ReplayStats:
    """What a replay did: rows published, lines skipped (with reasons), wall time, and what each
    estimator that reported on the target received, accepted and rejected."""

    published: int = 0
    skipped: list[Skipped] = field(default_factory=list)
    wall_s: float = 0.0
    stopped_early: bool = False
    estimators: list[EstimatorAck] = field(default_factory=list)
    matched: bool = False  # a subscriber of the position key was seen
    peers: int = 0  # zenoh peers and routers the session was connected to

    def nobody_reason(self) -> str | None:
        """Why no estimator reported (None: one did, or nothing was published): the reached-nobody line."""
        if self.estimators or not self.published:
            return None
        if not self.peers:
            return "no zenoh peer or router connected (check --connect and the certificates; -v shows why)"
        if not self.matched:
            return f"connected to {self.peers} zenoh node(s), but none subscribes to the position key"
        return "a subscriber took the fixes, but no estimator reported on this target"

    def refused_as_seen(self) -> bool:
        """True when every estimator that reported refused every fix it got as already seen."""
        return bool(self.estimators) and all(
            a.accepted == 0 and a.rejected.get("duplicate", 0) + a.rejected.get("time_order", 0) > 0
            for a in self.estimators
        )

    def estimator_lines(self) -> list[str]:
        """One line per estimator (with a hint when it refused the fixes as already seen)."""
        out = []
        for a in self.estimators:
            why = ", ".join(f"{k} {v}" for k, v in sorted(a.rejected.items()))
            out.append(
                f"estimator {a.node_id}: received {a.received}, accepted {a.accepted}, rejected "
                f"{sum(a.rejected.values())}{f' ({why})' if why else ''}"
                f"{f', dropped under overload {a.dropped}' if a.dropped else ''}"
            )
            seen = a.rejected.get("duplicate", 0) + a.rejected.get("time_order", 0)
            if seen and seen >= a.received - a.accepted > 0:
                out.append(
                    f"  {seen} fix(es) refused as already seen (duplicate seq or older than the track): "
                    "this estimator saw this source before; restart it or replay under another --target-id"
                )
        return out


def _float(text: str, name: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{name}={text.strip()[:30]!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"{name}={text.strip()[:30]!r} is not finite")
    return value


def parse_lines(lines: Iterable[str]) -> tuple[list[Row], list[Skipped]]:
    """Rows and skipped lines of CSV text (see the module docstring for the format)."""
    rows: list[Row] = []
    skipped: list[Skipped] = []
    columns: tuple[str, ...] | None = None
    last_t = -math.inf
    for lineno, raw in enumerate(lines, start=1):
        text = raw.split("#", 1)[0].strip()
        if not text:
            continue
        fields = [f.strip() for f in next(csv.reader([text]))]
        if columns is None and not rows and not skipped and fields and _is_header(fields):
            names = tuple(f.lower() for f in fields)
            if (
                not {"t", "x", "y"} <= set(names)
                or not set(names) <= set(_COLUMNS)
                or len(set(names)) != len(names)
            ):
                raise BridgeError(
                    f"line {lineno}: header {fields} must name t, x, y and optionally sigma, once each"
                )
            columns = names
            continue
        cols = columns or _COLUMNS[: len(fields)]
        try:
            if (columns is None and len(fields) not in (3, 4)) or (
                columns is not None and len(fields) != len(columns)
            ):
                expected = len(columns) if columns else "3 or 4"
                raise ValueError(f"expected {expected} fields, got {len(fields)}")
            values = {name: _float(f, name) for name, f in zip(cols, fields, strict=True)}
            sigma = values.get("sigma")
            if sigma is not None and sigma <= 0.0:
                raise ValueError(f"sigma={sigma!r} must be positive")
            if values["t"] < last_t:
                raise ValueError(f"t={values['t']!r} goes back in time (previous row t={last_t!r})")
        except ValueError as exc:
            skipped.append(Skipped(lineno, str(exc)))
            continue
        last_t = values["t"]
        rows.append(Row(lineno, values["t"], values["x"], values["y"], sigma))
    return rows, skipped


def _is_header(fields: list[str]) -> bool:
    try:
        float(fields[0])
    except ValueError:
        return fields[0].lower() in _COLUMNS
    return False


def read_rows(path: str | Path) -> tuple[list[Row], list[Skipped]]:
    """``parse_lines`` of a file; an unreadable file is a ``BridgeError``."""
    p = Path(path)
    try:
        with p.open(encoding="utf-8", errors="replace", newline="") as fh:
            return parse_lines(fh)
    except OSError as exc:
        raise BridgeError(f"{p}: cannot read ({exc.strerror})") from None


def source_rate_hz(rows: list[Row], rate: float | None) -> float | None:
    """Rows per second of wall time at this replay rate (None: unpaced or unknown)."""
    if rate is None or len(rows) < 2 or rows[-1].t <= rows[0].t:
        return None
    return (len(rows) - 1) / (rows[-1].t - rows[0].t) * rate


def replay(
    session: Any,
    keys: Keys,
    target_id: str,
    rows: list[Row],
    *,
    rate: float | None = 1.0,
    cdr: bool = False,
    frame: str = "world",
    wait_subscriber_s: float = 5.0,
    ack_timeout_s: float = 10.0,
    stop: threading.Event | None = None,
    progress: bool = False,
    cache_s: float = 10.0,
) -> ReplayStats:
    """Publish ``rows`` on ``keys.position(target_id)``; ``rate`` None = unpaced, else a speed-up factor.

    Then wait up to ``ack_timeout_s`` until the estimators' status shows every row received.
    ``progress``: a bar of the rows published (stderr)."""
    if rate is not None and not (math.isfinite(rate) and rate > 0.0):
        raise BridgeError(f"replay rate must be a positive number, got {rate!r}")
    if not (math.isfinite(cache_s) and cache_s > 0.0):
        raise BridgeError(f"replay cache must be a positive number of seconds, got {cache_s!r}")
    encoding = codecs.POSITION_CDR_ENCODING if cdr else codecs.POSITION_JSON_ENCODING
    encode = codecs.encode_position_cdr if cdr else codecs.encode_position
    statuses: queue.Queue[bytes] = queue.Queue()
    status_sub = session.declare_subscriber(
        keys.status("estimator", "*"), lambda s: statuses.put(s.payload.to_bytes())
    )
    source = PositionSource(
        session,
        keys.position(target_id),
        encoding=encoding,
        cache_max_samples=cache_samples(source_rate_hz(rows, rate), cache_s),
    )
    stats = ReplayStats()
    try:
        stats.matched = wait_subscriber_s > 0 and source.wait_matched(wait_subscriber_s, stop)
        if wait_subscriber_s > 0 and not stats.matched:
            log.warning(
                "replay: no subscriber on %s after %.1f s; publishing anyway (a late one gets the cache)",
                keys.position(target_id),
                wait_subscriber_s,
            )
        t_wall0 = time.monotonic()
        for seq, row in _paced(rows, rate, t_wall0, stop, progress):
            source.put(
                encode(codecs.PositionMsg(t=row.t, x=row.x, y=row.y, sigma=row.sigma, seq=seq, frame=frame))
            )
            stats.published += 1
        stats.stopped_early = stats.published < len(rows)
        stats.wall_s = time.monotonic() - t_wall0
        if ack_timeout_s > 0 and stats.published:
            stats.estimators = _acks(statuses, target_id, stats.published, ack_timeout_s, stop)
        stats.peers = connected_nodes(session)
        stats.matched = stats.matched or bool(stats.estimators)
    finally:
        source.close()
        status_sub.undeclare()
    return stats


def _paced(
    rows: list[Row], rate: float | None, t_wall0: float, stop: threading.Event | None, progress: bool
) -> Iterator[tuple[int, Row]]:
    """``(seq, row)`` when each row is due at ``rate`` (None: at once), until ``stop`` is set."""
    from tqdm import tqdm

    t_src0 = rows[0].t if rows else 0.0
    for seq, row in enumerate(tqdm(rows, unit="row", disable=not progress, leave=False)):
        if stop is not None and stop.is_set():
            return
        if rate is not None:
            due = t_wall0 + (row.t - t_src0) / rate
            while (wait := due - time.monotonic()) > 0:
                if stop is not None and stop.is_set():
                    return
                time.sleep(min(wait, 0.1))
        yield seq, row


def _acks(
    statuses: queue.Queue[bytes],
    target_id: str,
    published: int,
    timeout_s: float,
    stop: threading.Event | None,
) -> list[EstimatorAck]:
    """The latest counters of every estimator reporting on ``target_id``, once each has received
    ``published`` fixes for it (or at the timeout)."""
    acks: dict[str, EstimatorAck] = {}
    deadline = time.monotonic() + timeout_s
    changed = time.monotonic()
    while (left := deadline - time.monotonic()) > 0 and not (stop is not None and stop.is_set()):
        if acks and all(a.received >= published for a in acks.values()):
            break
        if acks and time.monotonic() - changed > 2.5:
            break  # the counts stopped moving (e.g. a restarted estimator that never saw the first rows)
        try:
            doc = json.loads(statuses.get(timeout=min(left, 0.2)))
            counts = doc["per_target"][target_id]
            node_id = str(doc["node_id"])
        except queue.Empty:
            continue
        except (ValueError, KeyError, TypeError):
            continue  # another target's status, or an estimator without per-target counts
        rejected = {
            k.removeprefix("rejected."): int(v) for k, v in counts.items() if k.startswith("rejected.")
        }
        before = acks.get(node_id)
        acks[node_id] = EstimatorAck(
            node_id=node_id,
            received=int(counts.get("received", 0)),
            accepted=int(counts.get("accepted", 0)),
            rejected=rejected,
            dropped=int(counts.get("dropped_oldest", 0)),
        )
        if acks[node_id] != before:
            changed = time.monotonic()
    return [acks[k] for k in sorted(acks)]
