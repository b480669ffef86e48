"""Scale-out by target: estimator processes of one share group split the target ids by a hash rule.

``mua-nbv estimator --share GROUP`` declares the liveliness token ``{prefix}/v1/share/estimator/{GROUP}/
{node_id}`` and watches the group's tokens. A target belongs to the live member with the highest
rendezvous weight ``blake2b(member, target id)`` (highest random weight hashing): every member computes
the same owner from the same member set, with no coordination, and a member joining or leaving moves
only the targets it wins or held (about 1/N of them). docs/scale-out.md has the design.

Every member still receives every fix (one subscription on ``target/*/position``); this gate sits
between the subscription (after cache recovery) and the inbox and hands over only the samples of the
targets this member owns. The others are counted ``not_owned`` and their target ids remembered, so that
when a member leaves (its token is gone: a killed process's link closes at once; a frozen one's within
the zenoh lease) the new owner knows which targets it takes over and replays their sources' caches
(``CacheRecovery.replay``): the whole cached track, in order, fused once. A ``belief/at`` query for a
target owned elsewhere is left unanswered here (the owner answers it). Thread-safe: the zenoh callbacks
ask ``owns``; the service loop applies a change of the member set (``changed``).
"""

from __future__ import annotations

import hashlib
import logging
import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

from bridge.errors import CodecError
from bridge.nodes.counters import Counters
from bridge.wire.keys import Keys, check_id

log = logging.getLogger("bridge.nodes.estimator")


def weight(member: str, target_id: str) -> int:
    """The rendezvous weight of ``member`` for ``target_id`` (the same in every process)."""
    digest = hashlib.blake2b(f"{member}\x00{target_id}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "big")


def owner(members: set[str] | frozenset[str], target_id: str) -> str:
    """The member that owns ``target_id`` (highest weight; ties, impossible in practice, by name)."""
    return max(members, key=lambda m: (weight(m, target_id), m))


class Shares:
    """This member's view of its share group and of the targets it owns."""

    def __init__(
        self, keys: Keys, group: str, node_id: str, counters: Counters, max_seen: int = 4096
    ) -> None:
        self.keys = keys
        self.group = check_id(group, "share group", allow_wildcard=False)
        self.node_id = node_id
        self.counters = counters
        self._lock = threading.Lock()
        self._members: frozenset[str] = frozenset({node_id})
        self._owned: dict[str, bool] = {}  # decisions for the current member set
        self._seen: OrderedDict[str, None] = OrderedDict()  # target ids owned elsewhere, newest last
        self._max_seen = max_seen
        self.version = 0  # bumped by every change of the member set (read by the loop)

    @property
    def token_key(self) -> str:
        return f"{self.keys.root}/share/estimator/{self.group}/{check_id(self.node_id, 'node id')}"

    @property
    def members_key(self) -> str:
        return f"{self.keys.root}/share/estimator/{self.group}/*"

    @property
    def members(self) -> frozenset[str]:
        with self._lock:
            return self._members

    def declare(self, session: Any, wait_s: float = 2.0) -> list[Any]:
        """Declare this member's token, read the members already there (bounded), then watch them."""
        token = session.liveliness().declare_token(self.token_key)
        for reply in session.liveliness().get(self.members_key, timeout=wait_s):
            if reply.ok is not None:
                self._member(str(reply.ok.key_expr), present=True)
        sub = session.liveliness().declare_subscriber(self.members_key, self._on_token, history=True)
        return [sub, token]

    def _on_token(self, sample: Any) -> None:
        import zenoh

        self._member(str(sample.key_expr), present=sample.kind == zenoh.SampleKind.PUT)

    def _member(self, key: str, present: bool) -> None:
        member = key.rsplit("/", 1)[-1]
        with self._lock:
            if member == self.node_id or (member in self._members) == present:
                return
            self._members = self._members | {member} if present else self._members - {member}
            self._owned.clear()
            self.version += 1
            members = sorted(self._members)
        log.info("estimator %s: share group %s is now %s", self.node_id, self.group, members)

    def owns(self, target_id: str) -> bool:
        """True if this member owns ``target_id`` now; otherwise the id is remembered for a takeover.

        A remembered target this member has won stays not owned until the loop takes it over
        (``take``, with its caches' replay started): its live fixes must not start the track ahead of
        the older fixes the replay brings."""
        with self._lock:
            mine = self._owned.get(target_id)
            if mine is None:
                mine = self._owned[target_id] = owner(self._members, target_id) == self.node_id
                if len(self._owned) > 4 * self._max_seen:
                    self._owned.clear()
            if mine:
                return target_id not in self._seen
            self._seen[target_id] = None
            self._seen.move_to_end(target_id)
            if len(self._seen) > self._max_seen:
                self._seen.popitem(last=False)
            return False

    def gained(self) -> list[str]:
        """The remembered targets this member owns now, still closed until ``take``."""
        with self._lock:
            return [t for t in self._seen if owner(self._members, t) == self.node_id]

    def take(self, target_id: str) -> None:
        """Open ``target_id`` to this member's gate (forgotten as remembered: it is its own now)."""
        with self._lock:
            self._seen.pop(target_id, None)

    def gate(self, deliver: Callable[[Any], None]) -> Callable[[Any], None]:
        """``deliver`` for the samples of the targets this member owns; the others are counted."""

        def on_sample(sample: Any) -> None:
            try:
                target_id = self.keys.parse_target(str(sample.key_expr))
            except CodecError:
                deliver(sample)  # refused by admission, which counts it
                return
            if self.owns(target_id):
                deliver(sample)
            else:
                self.counters.incr("not_owned")

        return on_sample

    def gate_query(self, handle: Callable[[Any], None]) -> Callable[[Any], None]:
        """``handle`` for the queries on this member's targets; others are left to their owner."""

        def on_query(query: Any) -> None:
            try:
                target_id = self.keys.parse_target(str(query.key_expr))
            except CodecError:
                handle(query)
                return
            if self.owns(target_id):
                handle(query)

        return on_query
