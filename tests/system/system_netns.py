"""The network-namespace LAN used by the "separate hosts" system test lives in ``bridge.procs``."""

from bridge.procs import NetnsLan, netns_unavailable_reason

__all__ = ["NetnsLan", "netns_unavailable_reason"]
