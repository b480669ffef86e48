"""Cache recovery: fetch from each source's zenoh cache what this subscriber is missing, by sequence number.

zenoh-ext 1.10.2's advanced publisher keeps its cache behind a queryable on
``<key>/@adv/pub/<zid>/<eid>/_``, the key of the liveliness token its publisher detection declares. A
query ``...?_sn=A..`` returns the cached samples whose source sn is at least A, oldest first, each
carrying ``source_info`` (the publisher's id and sn); they come back on the publisher's key, so the
query accepts any reply key. The advanced subscriber's own history query misses the older cached samples
of a source it finds after that query (it delivers the live ones arriving meanwhile and drops the
older ones), so recovery cannot rely on it. This glue sits between the subscriber's callback and the
estimator's inbox, and does not depend on when or in which order sources are found:

- a source is *learned of* by its liveliness token (at start: the tokens already declared; after a
  reconnect: the token declared again; a new publisher) or by its first sample, whichever comes first;
- then its live samples are held back, its cache is asked for every sn above what was handed over,
  and held plus fetched samples are handed over in sn order, each sn once, waiting (bounded) for room
  in the inbox instead of overflowing it;
- afterwards samples pass straight through; one already handed over (the subscriber's own history or
  heartbeat recovery repeating what the query fetched) is dropped and counted ``cache_duplicate``; a
  jump in sn asks the cache for the gap.

This layer knows only zenoh's sn. What it hands over still goes through the estimator's own checks of
the payload's ``seq`` (duplicate, late fill), which decide what is fused. Counters:
``cache_queries``, ``cache_query_failed``, ``cache_recovered`` (samples only the query supplied),
``cache_duplicate``, ``cache_replays`` (sources asked again for their whole cache by ``replay``: a
target another estimator of a share group handed over, ``estimator_share``).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from bridge.nodes.counters import Counters

log = logging.getLogger(__name__)

ADV_PUB = "/@adv/pub/"


@dataclass
class _Source:
    """What was handed over for one publisher: every sn <= ``floor``, plus ``above``."""

    floor: int = -1
    highest: int = -1
    above: set[int] = field(default_factory=set)
    recovering: bool = False
    held: dict[int, Any] = field(default_factory=dict)
    cache_key: str = ""  # where its cache answers

    def seen(self, sn: int) -> bool:
        return sn <= self.floor or sn in self.above

    def raise_floor(self, floor: int) -> None:
        """Every sn <= ``floor`` counts as done (handed over, or gone from every cache)."""
        if floor > self.floor:
            self.floor = floor
            self.above = {sn for sn in self.above if sn > floor}
        while self.floor + 1 in self.above:
            self.floor += 1
            self.above.discard(self.floor)
        self.highest = max(self.highest, self.floor)

    def mark(self, sn: int, max_above: int) -> None:
        self.above.add(sn)
        self.highest = max(self.highest, sn)
        self.raise_floor(self.floor)
        if len(self.above) > max_above:  # a gap no cache fills: give it up rather than grow
            self.raise_floor(min(self.above) - 1)


def source_of(sample: Any) -> tuple[str, int] | None:
    """``("zid/eid", sn)`` of a sample from an advanced publisher; None when it carries no source info."""
    info = sample.source_info
    if info is None or info.source_sn is None:
        return None
    return f"{info.source_id.zid}/{info.source_id.eid}", int(info.source_sn)


def cache_key_of_token(token_key: str) -> tuple[str, str] | None:
    """``("zid/eid", cache key)`` of an advanced publisher's token ``<key>/@adv/pub/<zid>/<eid>/<meta>``."""
    head, sep, tail = token_key.partition(ADV_PUB)
    parts = tail.split("/")
    if not sep or not head or len(parts) < 3:
        return None
    return f"{parts[0]}/{parts[1]}", token_key


class CacheRecovery:
    """Thread-safe. ``on_sample`` is the subscriber's callback; ``deliver`` gets each sample once, in sn
    order per source; ``has_room`` says whether the consumer can take one more now."""

    def __init__(
        self,
        session: Any,
        key_expr: str,
        deliver: Callable[[Any], None],
        counters: Counters,
        *,
        has_room: Callable[[], bool] = lambda: True,
        query_timeout_s: float = 5.0,
        room_wait_s: float = 10.0,
        max_sources: int = 256,
        max_above: int = 4096,
        max_held: int = 200_000,
    ) -> None:
        self._session = session
        self._key_expr = key_expr
        self._deliver = deliver
        self._counters = counters
        self._has_room = has_room
        self.query_timeout_s = query_timeout_s
        self.room_wait_s = room_wait_s
        self._max_sources = max_sources
        self._max_above = max_above
        self._max_held = max_held
        self._lock = threading.Lock()
        self._sources: OrderedDict[str, _Source] = OrderedDict()
        self._jobs: queue.Queue[tuple[str, str, int, int | None, bool] | None] = queue.Queue()
        self._stop = threading.Event()
        self._worker = threading.Thread(target=self._work, name="cache-recovery", daemon=True)
        self._tokens: Any = None

    def start(self) -> None:
        """Start the worker and watch the sources' tokens (those already declared are reported first)."""
        self._worker.start()
        self._tokens = self._session.liveliness().declare_subscriber(
            f"{self._key_expr}{ADV_PUB}**", self._on_token, history=True
        )

    def close(self) -> None:
        """Stop watching and fetching (bounded by one query's timeout); held samples are handed over."""
        if self._tokens is not None:
            self._tokens.undeclare()
            self._tokens = None
        self._stop.set()
        self._jobs.put(None)
        if self._worker.is_alive():
            self._worker.join(self.query_timeout_s + 1.0)

    # ------------------------------------------------------------------ zenoh callbacks
    def _on_token(self, sample: Any) -> None:
        import zenoh

        if sample.kind != zenoh.SampleKind.PUT:
            return  # a source gone keeps its record: when it is back, only what is missing is asked for
        parsed = cache_key_of_token(str(sample.key_expr))
        if parsed is not None:
            self._learn(parsed[0], parsed[1], None)

    def on_sample(self, sample: Any) -> None:
        """The subscriber's callback: hold, drop (already handed over) or hand over the sample."""
        got = source_of(sample)
        if got is None:
            self._deliver(sample)
            return
        sid, sn = got
        cache_key = f"{sample.key_expr}{ADV_PUB}{sid}/**"
        with self._lock:
            src = self._sources.get(sid)
            if src is None:
                src = self._add(sid)
                self._begin(src, sid, cache_key, None)
            src.cache_key = src.cache_key or cache_key
            if src.recovering and len(src.held) < self._max_held:
                src.held[sn] = sample
                return
            if src.seen(sn):
                self._counters.incr("cache_duplicate")
                return
            gap_from = src.highest + 1
            src.mark(sn, self._max_above)
            self._deliver(sample)
            if sn > gap_from > 0:  # a jump: ask the cache for the sns skipped (they come as late fills)
                self._jobs.put((sid, cache_key, gap_from, sn - 1, False))

    # ------------------------------------------------------------------ bookkeeping (under the lock)
    def _add(self, sid: str) -> _Source:
        src = _Source()
        self._sources[sid] = src
        while len(self._sources) > self._max_sources:
            self._sources.popitem(last=False)
        return src

    def _begin(self, src: _Source, sid: str, cache_key: str, upto: int | None) -> None:
        src.recovering = True
        self._jobs.put((sid, cache_key, src.floor + 1, upto, True))

    def _learn(self, sid: str, cache_key: str, upto: int | None) -> None:
        with self._lock:
            src = self._sources.get(sid) or self._add(sid)
            src.cache_key = src.cache_key or cache_key
            if not src.recovering:
                self._begin(src, sid, cache_key, upto)

    def replay(self, key: str, first: Callable[[], None] | None = None) -> int:
        """Hand over again everything the caches of the sources publishing on ``key`` still hold, in sn
        order, live samples held meanwhile (a target this subscriber's consumer takes over, whose
        samples it dropped until now). ``first`` runs under the lock before the reset: samples are
        handed over under it too, so one live sample is either before both (and in the caches) or held
        after both. Returns the number of sources asked."""
        n = 0
        with self._lock:
            if first is not None:
                first()
            for sid, src in self._sources.items():
                if src.cache_key.startswith(f"{key}{ADV_PUB}"):
                    src.floor, src.highest, src.above = -1, -1, set()
                    src.recovering = True
                    self._jobs.put((sid, src.cache_key, 0, None, True))
                    n += 1
        self._counters.incr("cache_replays", n)
        return n

    # ------------------------------------------------------------------ the worker
    def _work(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None or self._stop.is_set():
                self._release_all()
                return
            jobs = [job]
            while len(jobs) < 64:  # the jobs queued meanwhile (a takeover asks many sources at once)
                try:
                    more = self._jobs.get_nowait()
                except queue.Empty:
                    break
                if more is None:
                    self._jobs.put(None)  # the stop marker, for the next round
                    break
                jobs.append(more)
            # every query in flight at once, then each source handed over in turn: n sources cost about
            # one round trip, not n
            asked = [(j, self._ask(j[1], j[2], j[3])) for j in jobs]
            for (sid, cache_key, _, _, full), replies in asked:
                self._hand_over(sid, self._collect(cache_key, replies), full)

    def _ask(self, cache_key: str, first: int, last: int | None) -> Any:
        """The query's reply handler (None: it could not be sent)."""
        import zenoh

        self._counters.incr("cache_queries")
        selector = f"{cache_key}?_sn={first}..{'' if last is None else last}"
        try:
            return self._session.get(
                selector,
                target=zenoh.QueryTarget.ALL,
                consolidation=zenoh.ConsolidationMode.NONE,
                accept_replies=zenoh.ReplyKeyExpr.ANY,
                timeout=self.query_timeout_s,
            )
        except Exception as exc:  # a failed query must not stop recovery of the other sources
            self._query_failed(cache_key, exc)
            return None

    def _collect(self, cache_key: str, replies: Any) -> dict[int, Any]:
        out: dict[int, Any] = {}
        if replies is None:
            return out
        try:
            for reply in replies:
                sample = reply.ok
                got = None if sample is None else source_of(sample)
                if got is not None:
                    out[got[1]] = sample
        except Exception as exc:
            self._query_failed(cache_key, exc)
            return {}
        return out

    def _query_failed(self, cache_key: str, exc: Exception) -> None:
        self._counters.incr("cache_query_failed")
        log.warning("cache recovery: query of %s failed: %s", cache_key, " ".join(str(exc).split())[:200])

    def _hand_over(self, sid: str, fetched: dict[int, Any], full: bool) -> None:
        """Hand over fetched (plus, for a ``full`` recovery, held) samples in sn order; a source under
        recovery stays held until none are left, and what is older than the oldest sample any cache
        still had is given up (the estimator counts it missed)."""
        pending = dict(fetched)
        first_round = True
        while True:
            with self._lock:
                src = self._sources.get(sid)
                if src is None:
                    return
                if full:
                    for sn, sample in src.held.items():
                        pending.setdefault(sn, sample)
                    src.held.clear()
                    if first_round and pending:
                        src.raise_floor(min(pending) - 1)
                todo = sorted(sn for sn in pending if not src.seen(sn))
                self._counters.incr("cache_duplicate", len(pending) - len(todo))
                if not todo:
                    if full:
                        src.recovering = False
                    return
                batch = [(sn, pending[sn]) for sn in todo]
                pending.clear()
            first_round = False
            for sn, sample in batch:
                self._wait_room()
                with self._lock:
                    if src.seen(sn):
                        self._counters.incr("cache_duplicate")
                        continue
                    src.mark(sn, self._max_above)
                    if sn in fetched:
                        self._counters.incr("cache_recovered")
                    self._deliver(sample)
            fetched = {}
            if not full:
                return

    def _wait_room(self) -> None:
        deadline = time.monotonic() + self.room_wait_s
        while not self._has_room() and time.monotonic() < deadline and not self._stop.is_set():
            time.sleep(0.005)

    def _release_all(self) -> None:
        with self._lock:
            for src in self._sources.values():
                for sn in sorted(src.held):
                    if not src.seen(sn):
                        src.mark(sn, self._max_above)
                        self._deliver(src.held[sn])
                src.held.clear()
                src.recovering = False
