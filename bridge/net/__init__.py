"""What services and clients share over zenoh: settings and sessions (the flag helper), presence
(liveliness, waiting for a match) and the cache/history bounds of advanced pub/sub.

Imports only ``bridge.wire``, ``bridge.errors``, ``mua_config`` and zenoh; ``nodes`` and ``clients``
build on it, never the other way (tests/test_dependency_rule.py).
"""
