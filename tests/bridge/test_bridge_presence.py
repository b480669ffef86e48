"""Waiting for a subscriber: False without one (bounded, or at once when stopped), True once one
matches. (A ``matching_status`` object is always truthy: only its ``matching`` field answers.)"""

from __future__ import annotations

import threading

from bridge.net.presence import wait_matched
from bridge.net.session import ZenohSettings, open_session


def test_wait_matched_waits_for_a_real_subscriber(endpoint: str) -> None:
    with (
        open_session(ZenohSettings(listen=(endpoint,))) as a,
        open_session(ZenohSettings(connect=(endpoint,))) as b,
    ):
        pub = a.declare_publisher("muatest/presence/x")
        assert pub.matching_status  # truthy even with nobody listening: the old replay check passed here
        assert wait_matched(pub, 0.3) is False
        stop = threading.Event()
        stop.set()
        assert wait_matched(pub, 30.0, stop) is False  # returns at once when stopped
        sub = b.declare_subscriber("muatest/presence/*", lambda _s: None)
        assert wait_matched(pub, 10.0) is True
        sub.undeclare()
        pub.undeclare()
