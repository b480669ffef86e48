"""One map-pose measurement (``{prefix}/v1/target/{id}/pose``, the planner's depth registration) through
the estimator service, with the same transaction as a fix (``estimator_fixes``): decode, frame,
duplicate ``seq``, ROS stamps, then ``Smoother.update_pose`` (which refuses a pose before the track's
first fix, a covariance below its sigma floors, or one older than its window), the encoding of every
output, and only then the publication. Refusals are counted by reason (``not_initialized``,
``invalid_measurement``, ``too_old``, ...) and change nothing.

A pose has no chi-square gate here: the registration gates itself against the predicted map pose and
its covariance before it publishes. A track rebuilt or restarted from its recent fixes starts again
without pose tracking (the next pose starts it anew).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from bridge.errors import CodecError
from bridge.nodes.estimator_checks import check_stamps
from bridge.nodes.seq_tracker import SeqVerdict
from estimator import EstimatorError

if TYPE_CHECKING:
    from bridge.nodes.estimator_fixes import FixProcessor
    from bridge.nodes.estimator_inbox import Position


def handle_pose(fp: FixProcessor, item: Position) -> None:
    """Apply one pose sample to its target's track (see the module docstring)."""
    from bridge.nodes.estimator_fixes import estimator_reason

    fp.counters.incr("received")
    fp.counters.incr("received_poses")
    admitted = fp.admit(item)
    if admitted is None:
        return
    target_id, msg = admitted
    track = fp.tracks.get(target_id)
    if track is None:
        message = f"no track of {target_id!r} yet: a pose needs a position fix first"
        fp._reject(item.key, target_id, "not_initialized", message)
        return
    if fp._seq(track, item, msg) is SeqVerdict.DUPLICATE:
        fp._reject(item.key, target_id, "duplicate", f"seq {msg.seq} of this source was seen already")
        return
    try:
        check_stamps(msg.t, msg.t + fp.rules.predict_dt_s)
    except CodecError as exc:
        fp._reject(item.key, target_id, exc.reason, str(exc).removeprefix(f"{exc.reason}: "))
        return
    try:
        current = track.smoother.update_pose(msg.t, msg.pose(), msg.cov_matrix())
    except EstimatorError as exc:  # refused by the smoother, which is unchanged
        fp._reject(item.key, target_id, estimator_reason(exc), str(exc))
        return
    except Exception as exc:
        fp._failed(track, msg.t, exc)
        return
    payloads: Any
    try:
        payloads = fp._outputs(target_id, track.seq + 1, track.smoother, current, ("pose", msg.t, msg.seq))
    except Exception as exc:
        fp._failed(track, msg.t, exc)
        return
    fp.counters.incr("accepted_poses")
    fp._publish(track, current, payloads)
