"""The share group's hash rule (``bridge.nodes.estimator_share``): every member computes the same owner,
the targets spread over the members, a member leaving moves only its own targets (to the survivors) and
one joining takes only targets it wins; the gate hands over the owned samples and remembers the others,
which a member that takes them over gets back from ``gained``."""

from __future__ import annotations

from collections import Counter
from types import SimpleNamespace

from bridge.nodes.counters import Counters
from bridge.nodes.estimator_share import Shares, owner
from bridge.wire.keys import Keys

KEYS = Keys()
IDS = [f"t{j}" for j in range(200)]


def test_the_owner_is_one_member_the_same_everywhere_and_the_targets_spread() -> None:
    members = {"a", "b", "c"}
    owners = {t: owner(members, t) for t in IDS}
    assert owners == {t: owner(set(sorted(members, reverse=True)), t) for t in IDS}  # order-free
    spread = Counter(owners.values())
    assert set(spread) == members and min(spread.values()) > 200 / 3 * 0.6, spread
    after_leave = {t: owner(members - {"c"}, t) for t in IDS}
    assert all(after_leave[t] == owners[t] for t in IDS if owners[t] != "c")  # only c's targets move
    after_join = {t: owner(members | {"d"}, t) for t in IDS}
    assert all(after_join[t] in (owners[t], "d") for t in IDS)  # a newcomer only takes what it wins


def test_the_gate_hands_over_owned_samples_and_remembers_the_rest_for_a_takeover() -> None:
    counters = Counters("estimator", "a")
    shares = Shares(KEYS, "g", "a", counters)
    shares._member(f"{KEYS.root}/share/estimator/g/b", present=True)
    assert shares.members == {"a", "b"} and shares.version == 1
    got: list[str] = []
    on_sample = shares.gate(lambda s: got.append(str(s.key_expr)))
    for t in IDS:
        on_sample(SimpleNamespace(key_expr=KEYS.position(t)))
    mine = {t for t in IDS if owner({"a", "b"}, t) == "a"}
    assert {KEYS.parse_target(k) for k in got} == mine and 0 < len(mine) < len(IDS)
    assert counters.as_dict()["not_owned"] == len(IDS) - len(mine)
    assert shares.gained() == []  # nothing new while b is there
    shares._member(f"{KEYS.root}/share/estimator/g/b", present=False)  # b is gone
    theirs = set(IDS) - mine
    assert shares.version == 2 and set(shares.gained()) == theirs
    # won but not yet taken over: still closed, so no live fix starts a track ahead of the cache replay
    t = sorted(theirs)[0]
    on_sample(SimpleNamespace(key_expr=KEYS.position(t)))
    assert KEYS.position(t) != got[-1] and counters.as_dict()["not_owned"] == len(theirs) + 1
    for t in theirs:
        shares.take(t)
    assert shares.gained() == [] and all(shares.owns(t) for t in theirs)
    on_sample(SimpleNamespace(key_expr=KEYS.position(t)))
    assert got[-1] == KEYS.position(t)
    on_sample(SimpleNamespace(key_expr="not/a/target/key"))  # passed on: admission refuses and counts it
    assert got[-1] == "not/a/target/key"
