"""The hand-packed Odometry CDR equals the rosbags serializer byte for byte, and decodes back."""

from __future__ import annotations

import numpy as np

from bridge.wire import ros
from estimator.belief import Belief


def test_odometry_packed_by_hand_equals_rosbags() -> None:
    rng = np.random.default_rng(2)
    frames = ["world", "map", "w", "odom_frame", "", "ümlaut"]
    for k in range(200):
        A = rng.normal(size=(4, 4))
        mean = rng.normal(0, 5, 4) * (0.0 if k % 7 == 0 else 1.0)  # some at rest (uniform heading)
        b = Belief(t=float(rng.uniform(-1e9, 2e9)), mean=mean, cov=A @ A.T, q_c=0.01, prev_heading_rad=0.3)
        frame, child = frames[k % len(frames)], frames[(k // 3) % len(frames)] or "object"
        ours = ros.encode_odometry(b, frame, child)
        assert ours == ros.encode_odometry_rosbags(b, frame, child)
        msg = ros.decode_odometry(ours)
        assert msg.header.frame_id == frame and msg.child_frame_id == child
        assert msg.pose.pose.position.x == float(mean[0])
