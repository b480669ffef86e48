"""The native ROS 2 node (``mua-nbv ros --rmw dds``): rclpy on the user's graph, our services over Zenoh.

Only this package imports rclpy, and only when a node is made (``load_rclpy``): the services, the cores
and the rest of the bridge run without the ``ros`` extra. The wheels need no sourced ROS install: the
``ros-wheels-bootstrapper`` they bring sets ``LD_LIBRARY_PATH`` for the interpreter at start-up, and
``RMW_IMPLEMENTATION`` defaults to ``rmw_fastrtps_cpp`` (docs/ros2.md).
"""

from __future__ import annotations

from types import ModuleType

from bridge.errors import BridgeError

INSTALL_HINT = "pip install 'mua-nbv[ros]'"


class RosExtraMissingError(BridgeError):
    """rclpy (the ``ros`` extra) is not installed."""


def load_rclpy() -> ModuleType:
    """``rclpy``, or ``RosExtraMissingError`` with the one line that says how to install it."""
    try:
        import rclpy
    except ImportError as exc:
        raise RosExtraMissingError(
            f"the native ROS 2 node needs rclpy ({exc.name or 'rclpy'} not importable): {INSTALL_HINT}"
        ) from None
    return rclpy
