"""Map-pose measurements (``{prefix}/v1/target/{id}/pose``, the planner's depth registration) through the
estimator service, with the same transaction as a fix (``estimator_fixes``): decode, frame, duplicate
``seq``, ROS stamps, then ``Smoother.update_pose`` (which refuses a pose before the track's first fix,
a covariance below its sigma floors, or one older than its window), the encoding of every output, and
only then the publication. Refusals are counted by reason (``not_initialized``,
``invalid_measurement``, ``too_old``, ...) and change nothing.

A pose has no chi-square gate here: the registration gates itself against the predicted map pose and
its covariance before it publishes. A track rebuilt or restarted from its recent fixes starts again
without pose tracking (the next pose starts it anew).
"""

from __future__ import annotations

from typing import Any

from bridge.errors import CodecError
from bridge.nodes.estimator_admit import Admission, Refusals
from bridge.nodes.estimator_inbox import Position
from bridge.nodes.estimator_outputs import Outputs, check_stamps
from estimator import EstimatorError
from estimator.sequence import SeqVerdict
from estimator.track import reason_of


class PoseStage:
    """One pose sample at a time (the service's loop thread only)."""

    def __init__(self, admission: Admission, outputs: Outputs, refusals: Refusals) -> None:
        self.admission = admission
        self.outputs = outputs
        self.refusals = refusals
        self.counters = refusals.counters

    def handle(self, item: Position) -> None:
        """Apply one pose sample to its target's track (see the module docstring)."""
        self.counters.incr("received")
        self.counters.incr("received_poses")
        admitted = self.admission.admit(item)
        if admitted is None:
            return
        target_id, msg = admitted
        target = self.admission.tracks.get(target_id)
        if target is None:
            message = f"no track of {target_id!r} yet: a pose needs a position fix first"
            self.refusals.reject(item.key, target_id, "not_initialized", message)
            return
        if self.admission.seq(target.track, item, msg) is SeqVerdict.DUPLICATE:
            message = f"seq {msg.seq} of this source was seen already"
            self.refusals.reject(item.key, target_id, "duplicate", message)
            return
        try:
            check_stamps(msg.t, msg.t + self.outputs.predict_dt_s)
        except CodecError as exc:
            self.refusals.codec(item.key, target_id, exc)
            return
        try:
            current = target.smoother.update_pose(msg.t, msg.pose(), msg.cov_matrix())
        except EstimatorError as exc:  # refused by the smoother, which is unchanged
            self.refusals.reject(item.key, target_id, reason_of(exc), str(exc))
            return
        except Exception as exc:
            self.outputs.failed(target, msg.t, exc)
            return
        payloads: Any
        try:
            ref = ("pose", msg.t, msg.seq)
            payloads = self.outputs.encode(target_id, target.seq + 1, target.smoother, current, ref)
        except Exception as exc:
            self.outputs.failed(target, msg.t, exc)
            return
        self.counters.incr("accepted_poses")
        self.outputs.publish(target, current, payloads)
