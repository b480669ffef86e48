"""The planner service's bounded depth intake (``FrameInbox``), without sessions: refusal by length,
drop-oldest per robot and over all robots, frames announced by a plan dropped last, the count of
handled frames a plan waits for, robots evicted only when idle, and duplicate seqs refused per robot
(a restarted robot renumbered, not locked out)."""

from __future__ import annotations

import time

import pytest

from bridge.nodes.counters import Counters
from bridge.nodes.planner_inbox import FrameInbox
from estimator.sequence import SeqVerdict

NEW, FILLED, DUP, RESTARTED = SeqVerdict.NEW, SeqVerdict.FILLED, SeqVerdict.DUPLICATE, SeqVerdict.RESTARTED


def _inbox(counters: Counters, **kw: float) -> FrameInbox:
    args = dict(
        max_bytes=100, per_robot=4, per_robot_bytes=1000, total_bytes=10_000, max_robots=3, idle_s=60.0
    )
    args.update(kw)
    return FrameInbox(counters, **args)  # type: ignore[arg-type]


def _indexes(inbox: FrameInbox, robot_id: str) -> list[int]:
    out = []
    while (qf := inbox.take(robot_id)) is not None:
        out.append(qf.index)
    return out


def test_a_payload_over_the_limit_is_refused_from_its_length() -> None:
    class Huge:  # a payload whose bytes must never be read: only its length
        def __len__(self) -> int:
            return 400 * 1024 * 1024

        def to_bytes(self) -> bytes:
            raise AssertionError("copied")

    c = Counters("planner", "t")
    inbox = _inbox(c)
    assert not inbox.offer("r", Huge())
    assert c["depth.rejected.too_large"] == 1 and inbox.waiting("r") == 0 and not inbox.known("r")
    assert inbox.offer("r", b"x" * 100)  # at the limit: accepted


def test_drop_oldest_keeps_the_latest_frames_and_counts_them() -> None:
    c = Counters("planner", "t")
    inbox = _inbox(c)
    for _ in range(10):
        inbox.offer("r", b"x" * 10)
    assert c["depth.dropped_stale"] == 6 and inbox.pop_dropped("r") == 6 and inbox.pop_dropped("r") == 0
    assert _indexes(inbox, "r") == [7, 8, 9, 10]
    # bytes bound per robot: 1000 bytes hold at most one 600-byte frame (the newest) ...
    c2 = Counters("planner", "t")
    small = _inbox(c2, max_bytes=1000)
    for _ in range(3):
        small.offer("r", b"x" * 600)
    assert _indexes(small, "r") == [3] and c2["depth.dropped_stale"] == 2


def test_the_bound_over_all_robots_takes_from_the_fullest() -> None:
    c = Counters("planner", "t")
    inbox = _inbox(c, max_bytes=100, per_robot=10, total_bytes=500)
    inbox.offer("quiet", b"x" * 100)
    for _ in range(6):
        inbox.offer("loud", b"x" * 100)
    assert inbox.nbytes <= 500 and inbox.waiting("quiet") == 1 and inbox.waiting("loud") == 4
    assert c["depth.dropped_stale"] == 2 and _indexes(inbox, "loud") == [3, 4, 5, 6]


def test_frames_announced_by_a_plan_are_dropped_last() -> None:
    c = Counters("planner", "t")
    inbox = _inbox(c)
    inbox.offer("r", b"1")
    inbox.protect("r", 3)  # a plan announced frames 1..3 (2 and 3 are not here yet)
    for _ in range(5):
        inbox.offer("r", b"x")  # frames 2..6
    # Frames 4, 5 were the oldest not announced: dropped before 1..3.
    assert _indexes(inbox, "r") == [1, 2, 3, 6] and c["depth.dropped_stale"] == 2
    assert c["depth.dropped_announced"] == 0
    inbox.protect("r", 100)  # every waiting frame announced: the bound still wins, counted apart
    for _ in range(5):
        inbox.offer("r", b"x")
    assert inbox.waiting("r") == 4 and c["depth.dropped_announced"] == 1


def test_handled_through_is_what_a_plan_waits_for() -> None:
    c = Counters("planner", "t")
    inbox = _inbox(c)
    assert inbox.handled_through("r", None) == 0
    for _ in range(3):
        inbox.offer("r", b"x")
    assert inbox.handled_through("r", None) == 0  # frame 1 waits
    first = inbox.take("r")
    assert first is not None and inbox.handled_through("r", first.index) == 0  # taken, not handled
    assert inbox.handled_through("r", None) == 1  # frame 1 handled; 2 waits
    for _ in range(6):
        inbox.offer("r", b"x")  # 4..9; frames 2..5 dropped (handled by dropping)
    assert _indexes(inbox, "r") == [6, 7, 8, 9] and inbox.handled_through("r", None) == 9


def test_a_new_robot_replaces_only_an_idle_one() -> None:
    c = Counters("planner", "t")
    inbox = _inbox(c, max_robots=2, idle_s=0.3)
    inbox.offer("a", b"x")
    inbox.offer("b", b"x")
    assert not inbox.offer("c", b"x")  # a and b have frames waiting: nobody is idle
    assert c["depth.rejected.too_many_robots"] == 1 and inbox.pop_evicted() == []
    assert _indexes(inbox, "a") == [1] and _indexes(inbox, "b") == [1]
    assert not inbox.offer("c", b"x")  # nothing waits, but both were active within idle_s
    time.sleep(0.35)
    inbox.touch("b")  # b is active again (a plan waiting, a frame fused)
    assert inbox.offer("c", b"x")
    assert inbox.pop_evicted() == ["a"] and inbox.known("b") and not inbox.known("a")
    assert c["robots_evicted"] == 1


def _admit(inbox: FrameInbox, robot_id: str, frames: list[tuple[int, float]]) -> list[SeqVerdict]:
    """Offer and admit ``(seq, t)`` frames of ``robot_id`` one by one (as the loop does)."""
    out = []
    for seq, t in frames:
        inbox.offer(robot_id, b"x")
        assert inbox.take(robot_id) is not None
        out.append(inbox.admit_seq(robot_id, seq, t))
    return out


def test_a_seq_accepted_once_is_a_duplicate_for_that_robot_only() -> None:
    inbox = _inbox(Counters("planner", "t"))
    assert _admit(inbox, "a", [(0, 0.0), (1, 1.0), (1, 1.0), (0, 0.0)]) == [NEW, NEW, DUP, DUP]
    assert _admit(inbox, "b", [(0, 0.0), (1, 1.0)]) == [NEW, NEW]  # the same seqs, another robot
    # A gap (2, 3 skipped) is filled by the late frames, once each.
    assert _admit(inbox, "a", [(4, 4.0), (2, 2.0), (3, 3.0), (2, 2.0)]) == [NEW, FILLED, FILLED, DUP]


def test_a_copy_stays_a_duplicate_while_a_renumbered_robot_is_accepted() -> None:
    inbox = _inbox(Counters("planner", "t"))
    frames = [(k, float(k)) for k in range(50)]
    assert set(_admit(inbox, "r", frames)) == {NEW}
    # Every frame sent again (a client resending what it kept): copies carry their own times.
    assert set(_admit(inbox, "r", frames)) == {DUP}
    # The robot restarted: seq 0 again, taken after everything accepted: numbered afresh, not refused.
    assert _admit(inbox, "r", [(0, 60.0), (1, 61.0), (0, 60.0), (2, 62.0)]) == [RESTARTED, NEW, DUP, NEW]
    # The old numbering is forgotten: seq 10 (accepted before the restart) is a new frame now.
    assert _admit(inbox, "r", [(10, 70.0), (10, 70.0)]) == [NEW, DUP]


def test_a_robot_whose_clock_went_back_too_is_renumbered_far_below_its_highest() -> None:
    inbox = _inbox(Counters("planner", "t"))
    assert _admit(inbox, "r", [(5, 5.0), (0, 0.0)])[-1] is DUP  # close below: refused until past 5
    assert _admit(inbox, "r", [(6, 1.0)]) == [NEW]
    far = _inbox(Counters("planner", "t"))
    assert _admit(far, "r", [(5000, 100.0), (0, 0.0), (1, 1.0), (0, 0.0)]) == [NEW, RESTARTED, NEW, DUP]


def test_history_goes_with_the_robot_and_starts_empty_in_a_new_inbox() -> None:
    inbox = _inbox(Counters("planner", "t"), max_robots=1, idle_s=0.05)
    assert _admit(inbox, "a", [(0, 0.0)]) == [NEW]
    time.sleep(0.1)
    assert _admit(inbox, "b", [(0, 0.0)]) == [NEW]  # a (idle) evicted with its map
    time.sleep(0.1)
    assert _admit(inbox, "a", [(0, 0.0)]) == [NEW]  # a fresh map: the frame is new to it
    restarted = _inbox(Counters("planner", "t"))  # a restarted planner knows nothing
    assert _admit(restarted, "a", [(0, 0.0)]) == [NEW]


@pytest.mark.parametrize("n_robots", [1, 3])
def test_memory_held_is_bounded_under_a_flood(n_robots: int) -> None:
    c = Counters("planner", "t")
    inbox = _inbox(c, max_bytes=100, per_robot=50, per_robot_bytes=1000, total_bytes=2000)
    for i in range(3000):
        inbox.offer(f"r{i % n_robots}", b"x" * 100)
        assert inbox.nbytes <= min(2000, 1000 * n_robots)
    assert c["depth.dropped_stale"] == 3000 - inbox.nbytes // 100


def test_the_event_queue_refuses_peer_inputs_past_its_bound() -> None:
    from bridge.net.session import ZenohSettings
    from bridge.nodes.planner import Event, PlannerNode
    from bridge.nodes.planner_state import PlannerNodeConfig

    class Sample:  # what the belief subscriber hands over: only its payload's length is read here
        def __init__(self, n: int) -> None:
            self.payload = b"x" * n

    node = PlannerNode(ZenohSettings(), node_config=PlannerNodeConfig(max_events=8))
    for _ in range(13):
        node.ingest.offer(Event("belief", Sample(100)))
    assert node.ingest.events.qsize() == 8 and node.counters["events.dropped_overflow"] == 5
    node.ingest.offer(Event("belief", Sample(10 * 1024 * 1024)))  # over the JSON limit: refused at once
    assert node.counters["belief.rejected.too_large"] == 1 and node.ingest.events.qsize() == 8
    node.ingest.on_query_done(0, [])  # the node's own query answers are never refused
    assert node.ingest.events.qsize() == 9
    # The planner's session drops a message over twice the depth limit before reassembling it.
    assert node.settings.max_message_bytes == 2 * node.cfg.max_depth_bytes + 1024 * 1024


@pytest.mark.parametrize(
    "field",
    ["max_pending_bytes", "max_queued_bytes", "max_depth_bytes", "max_events", "robot_idle_s"],
)
def test_planner_node_bounds_are_validated(field: str) -> None:
    from bridge.errors import SettingsError
    from bridge.nodes.planner_state import PlannerNodeConfig

    with pytest.raises(SettingsError, match=field):
        PlannerNodeConfig(**{field: 0})  # type: ignore[arg-type]


def test_zenoh_max_message_bytes_reaches_the_config() -> None:
    import json

    from bridge.errors import SettingsError
    from bridge.net.session import ZenohSettings, to_zenoh_config

    c = to_zenoh_config(ZenohSettings(max_message_bytes=33 * 1024 * 1024))
    assert json.loads(c.get_json("transport/link/rx/max_message_size")) == 33 * 1024 * 1024
    with pytest.raises(SettingsError, match="max_message_bytes"):
        ZenohSettings(max_message_bytes=-1)
