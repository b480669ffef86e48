"""Belief messages of the v1 contract (re-exported by ``bridge.wire.codecs``): the estimator's
``belief`` stream and the ``belief/at`` reply. Layout in ``bridge.wire.codecs``' docstring; floats
round-trip bit-exactly, the pose-tracking fields included."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from bridge.errors import CodecError
from bridge.wire.fields import (
    MAX_ABS_COORD_M,
    MAX_ABS_TIME_S,
    MAX_JSON_BYTES,
    WIRE_VERSION,
    as_bool,
    as_float,
    as_float_array,
    as_int,
    as_str,
    check_keys,
    check_kind,
    check_version,
    dump_json,
    load_json_object,
)
from bridge.wire.keys import check_id
from estimator.belief import Belief
from estimator.errors import ConfigError


@dataclass(frozen=True, eq=False)
class BeliefMsg:
    """Published by the estimator after each accepted measurement (a backlog of one target's fixes is
    folded into one belief, after its last fix): current and one-step predictive belief;
    ``measurement`` = ``(kind, t, seq)`` of the measurement it follows (``"position"`` or ``"pose"``)."""

    current: Belief
    predicted: Belief
    seq: int
    backend: str
    target_id: str
    measurement: tuple[str, float, int | None] | None = None


_BELIEF_FIELDS = {"t", "mean", "cov", "q_c", "prev_heading_rad", "min_speed_mps", "backend"}
_POSE_TRACKING_FIELDS = {"full_mean", "full_cov", "q_yaw", "q_anchor", "q_anchor_yaw"}


def _belief_to_obj(b: Belief) -> dict[str, Any]:
    return b.to_dict()  # plain floats and lists; the pose-tracking fields only when tracking


def _check_cov(cov: np.ndarray, name: str) -> None:
    # Symmetric to rounding (smoothers leave last-bit asymmetry), with a non-negative diagonal.
    if np.any(np.diag(cov) < 0.0):
        raise CodecError("bad_value", f"{name} has a negative variance")
    if np.max(np.abs(cov - cov.T)) > 1e-9 * max(1.0, float(np.max(np.abs(cov)))):
        raise CodecError("bad_value", f"{name} is not symmetric")


def _belief_from_obj(obj: Any, what: str) -> Belief:
    if not isinstance(obj, dict):
        raise CodecError("bad_type", f"{what} must be an object")
    tracked = bool(_POSE_TRACKING_FIELDS & obj.keys())
    check_keys(
        obj,
        _BELIEF_FIELDS | (_POSE_TRACKING_FIELDS if tracked else set()),
        ({"anchor_turns"} if tracked else set()) | {"consistency"},
        what,
    )
    t = as_float(obj["t"], f"{what}.t", MAX_ABS_TIME_S)
    mean = as_float_array(obj["mean"], (4,), f"{what}.mean", MAX_ABS_COORD_M)
    cov = as_float_array(obj["cov"], (4, 4), f"{what}.cov")
    _check_cov(cov, f"{what}.cov")
    q_c = as_float(obj["q_c"], f"{what}.q_c", 1e6)
    min_speed = as_float(obj["min_speed_mps"], f"{what}.min_speed_mps", 1e6)
    if q_c < 0.0 or min_speed < 0.0:
        raise CodecError("bad_value", f"{what}: q_c and min_speed_mps must be non-negative")
    prev = as_float(obj["prev_heading_rad"], f"{what}.prev_heading_rad", 1e6)
    backend = as_str(obj["backend"], f"{what}.backend", 64)
    extra: dict[str, Any] = {}
    if "consistency" in obj:  # optional: only sent while the estimator's consistency monitor is on
        extra["consistency"] = as_str(obj["consistency"], f"{what}.consistency", 16)
    if tracked:
        full_mean = as_float_array(obj["full_mean"], (9,), f"{what}.full_mean", MAX_ABS_COORD_M)
        full_cov = as_float_array(obj["full_cov"], (9, 9), f"{what}.full_cov")
        _check_cov(full_cov, f"{what}.full_cov")
        if not (np.array_equal(full_mean[:4], mean) and np.array_equal(full_cov[:4, :4], cov)):
            raise CodecError("bad_value", f"{what}: mean/cov are not the leading block of full_mean/full_cov")
        extra = {"full_mean": full_mean, "full_cov": full_cov}
        for name in ("q_yaw", "q_anchor", "q_anchor_yaw"):
            extra[name] = as_float(obj[name], f"{what}.{name}", 1e6)
            if extra[name] < 0.0:
                raise CodecError("bad_value", f"{what}.{name} must be non-negative")
        if "anchor_turns" in obj:  # optional: a belief without it holds the anchor over a prediction
            extra["anchor_turns"] = as_bool(obj["anchor_turns"], f"{what}.anchor_turns")
    try:
        return Belief(
            t=t,
            mean=mean,
            cov=cov,
            q_c=q_c,
            prev_heading_rad=prev,
            min_speed_mps=min_speed,
            backend=backend,
            **extra,
        )
    except ConfigError as exc:
        raise CodecError("bad_value", f"{what}: {exc}") from None


def encode_belief(msg: BeliefMsg) -> bytes:
    """JSON ``{"v", "kind": "belief_msg", "target_id", "seq", "backend", "current", "predicted"}``."""
    check_id(msg.target_id, "target_id", allow_wildcard=False)
    obj: dict[str, Any] = {
        "v": WIRE_VERSION,
        "kind": "belief_msg",
        "target_id": msg.target_id,
        "seq": as_int(msg.seq, "seq"),
        "backend": str(msg.backend),
        "current": _belief_to_obj(msg.current),
        "predicted": _belief_to_obj(msg.predicted),
    }
    if msg.measurement is not None:
        obj["measurement"] = _measurement_obj(_measurement_ref(msg.measurement))
    return dump_json(obj)


def _measurement_ref(value: Any) -> tuple[str, float, int | None]:
    if isinstance(value, dict):  # from the wire
        check_keys(value, {"kind", "t"}, {"seq"}, "measurement")
        kind, t, seq = value["kind"], value["t"], value.get("seq")
    elif isinstance(value, tuple) and len(value) == 3:  # from a BeliefMsg
        kind, t, seq = value
    else:
        raise CodecError("bad_type", "measurement must be an object {kind, t, seq}")
    if kind not in ("position", "pose"):
        raise CodecError("bad_value", f"measurement.kind must be 'position' or 'pose', got {kind!r:.40}")
    seq_ok = None if seq is None else as_int(seq, "measurement.seq")
    return kind, as_float(t, "measurement.t", MAX_ABS_TIME_S), seq_ok


def _measurement_obj(ref: tuple[str, float, int | None]) -> dict[str, Any]:
    kind, t, seq = ref
    return {"kind": kind, "t": t} if seq is None else {"kind": kind, "t": t, "seq": seq}


def decode_belief(payload: Any, *, max_bytes: int = MAX_JSON_BYTES) -> BeliefMsg:
    """Inverse of ``encode_belief``; ``predicted.t`` must not precede ``current.t``."""
    obj = load_json_object(payload, max_bytes)
    check_version(obj, "belief")
    check_kind(obj, "belief_msg")
    required = {"v", "kind", "target_id", "seq", "backend", "current", "predicted"}
    check_keys(obj, required, {"measurement"}, "belief")
    current = _belief_from_obj(obj["current"], "current")
    predicted = _belief_from_obj(obj["predicted"], "predicted")
    if predicted.t < current.t:
        raise CodecError("bad_value", "predicted belief precedes the current one")
    target_id = check_id(as_str(obj["target_id"], "target_id", 128), "target_id", allow_wildcard=False)
    return BeliefMsg(
        current=current,
        predicted=predicted,
        seq=as_int(obj["seq"], "seq"),
        backend=as_str(obj["backend"], "backend", 64),
        target_id=target_id,
        measurement=None if "measurement" not in obj else _measurement_ref(obj["measurement"]),
    )


def encode_belief_single(b: Belief) -> bytes:
    """JSON of one belief (the ``belief/at`` reply): ``{"v", "kind": "belief", ...belief fields}``."""
    return dump_json({"v": WIRE_VERSION, "kind": "belief", **_belief_to_obj(b)})


def decode_belief_single(payload: Any, *, max_bytes: int = MAX_JSON_BYTES) -> Belief:
    """Inverse of ``encode_belief_single``."""
    obj = load_json_object(payload, max_bytes)
    check_version(obj, "belief")
    check_kind(obj, "belief")
    body = {k: v for k, v in obj.items() if k not in ("v", "kind")}
    return _belief_from_obj(body, "belief")
