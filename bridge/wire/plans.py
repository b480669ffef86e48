"""Plan request / reply / error codecs (JSON, versioned, strict); re-exported by ``bridge.wire.codecs``.

A reply carries the chosen pose, the expected score, every candidate (base pose, 4x4 camera pose,
feasibility, score), timing per stage, the degraded flag and (optional, when the policy scored) the
Monte Carlo ``samples`` the scores averaged over, as ``[x_m, y_m, yaw_rad]`` rows, at most
``MAX_PLAN_SAMPLES`` of them (a larger set sends its first ones: the draws are i.i.d.). A reply
without ``samples`` decodes to an empty set. Scores may be NaN ("not scored") or
infinite; JSON has no such numbers, so those travel as the strings ``"nan"``, ``"inf"``, ``"-inf"``.
The plan log (``plan/log``) is what was asked and what was chosen.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from bridge.errors import CodecError, PlanRemoteError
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
    float_or_special,
    load_json_object,
    parse_float_or_special,
)
from bridge.wire.keys import check_id

if TYPE_CHECKING:
    from planner import Candidate, PlanRequest, PlanResult

MAX_PLAN_REPLY_BYTES = 4 * 1024 * 1024
MAX_CANDIDATES = 4096
MAX_TEAM = 16  # robots of one joint plan (the planner keeps at most max_robots maps anyway)
#: Monte Carlo samples a plan reply carries at most (about 60 bytes each; the paper's method draws 40).
MAX_PLAN_SAMPLES = 1024


# ---------------------------------------------------------------------------------------------- request
def encode_plan_request(req: PlanRequest, episode_id: str) -> bytes:
    """JSON ``{"v", "kind": "plan_request", "episode_id", "t_s", "dt_s", "robot_pose", "limits", ...}``."""
    check_id(episode_id, "episode_id", allow_wildcard=False)
    policy: Any = req.policy
    policy = getattr(policy, "value", policy)  # a planner.Policy enum or its string
    obj: dict[str, Any] = {
        "v": WIRE_VERSION,
        "kind": "plan_request",
        "episode_id": episode_id,
        "t_s": float(req.t_s),
        "dt_s": float(req.dt_s),
        "robot_pose": [float(v) for v in req.robot_pose],
        "limits": [float(v) for v in req.limits],
        "rng_seed": int(req.rng_seed),
        "iteration": int(req.iteration),
        "policy": policy,
    }
    # Optional fields only when set: a single-robot request keeps the bytes it always had.
    if req.team:
        obj["team"] = [check_id(r, "team robot id", allow_wildcard=False) for r in req.team]
    if req.target_id is not None:
        obj["target_id"] = check_id(req.target_id, "target_id", allow_wildcard=False)
    return dump_json(obj)


def _team(obj: Any) -> tuple[str, ...]:
    """A joint plan's robot ids: 2..MAX_TEAM distinct key chunks."""
    if not isinstance(obj, list) or not 2 <= len(obj) <= MAX_TEAM:
        raise CodecError("bad_value", f"team must be a list of 2..{MAX_TEAM} robot ids")
    team = tuple(
        check_id(as_str(r, "team robot id", 128), "team robot id", allow_wildcard=False) for r in obj
    )
    if len(set(team)) != len(team):
        raise CodecError("bad_value", f"team names a robot twice: {list(team)}")
    return team


def decode_plan_request(payload: Any, *, max_bytes: int = MAX_JSON_BYTES) -> tuple[PlanRequest, str]:
    """``(PlanRequest, episode_id)``; ``dt_s > 0``, limits ``>= 0``, seed in [0, 2^64), known policy/null."""
    from planner import PlanRequest, policy_names  # the planner core owns the request and the policies

    obj = load_json_object(payload, max_bytes)
    check_version(obj, "plan request")
    check_kind(obj, "plan_request")
    check_keys(
        obj,
        {"v", "kind", "episode_id", "t_s", "dt_s", "robot_pose", "limits", "rng_seed", "iteration", "policy"},
        {"team", "target_id"},
        "plan request",
    )
    episode_id = check_id(as_str(obj["episode_id"], "episode_id", 128), "episode_id", allow_wildcard=False)
    t_s = as_float(obj["t_s"], "t_s", MAX_ABS_TIME_S)
    dt_s = as_float(obj["dt_s"], "dt_s", 1e6)
    if dt_s <= 0.0:
        raise CodecError("bad_value", f"dt_s must be positive, got {dt_s!r}")
    pose = as_float_array(obj["robot_pose"], (3,), "robot_pose", MAX_ABS_COORD_M)
    limits = as_float_array(obj["limits"], (2,), "limits", 1e6)
    if np.any(limits < 0.0):
        raise CodecError("bad_value", "limits must be non-negative")
    policy = obj["policy"]
    if policy is not None:
        names = policy_names()
        if as_str(policy, "policy", 32) not in names:
            raise CodecError("bad_value", f"policy {policy!r} is not one of {list(names)}")
    req = PlanRequest(
        t_s=t_s,
        dt_s=dt_s,
        robot_pose=(float(pose[0]), float(pose[1]), float(pose[2])),
        limits=(float(limits[0]), float(limits[1])),
        rng_seed=as_int(obj["rng_seed"], "rng_seed", 0, 2**64 - 1),
        iteration=as_int(obj["iteration"], "iteration"),
        policy=policy,
        team=_team(obj["team"]) if "team" in obj else (),
        target_id=(
            check_id(as_str(obj["target_id"], "target_id", 128), "target_id", allow_wildcard=False)
            if "target_id" in obj
            else None
        ),
    )
    return req, episode_id


# ---------------------------------------------------------------------------------------------- reply
def _candidate_to_obj(c: Candidate) -> dict[str, Any]:
    return {
        "base_pose": [float(v) for v in c.base_pose],
        "T_world_cam": [float(v) for v in np.asarray(c.T_world_cam, dtype=float).reshape(16)],
        "feasible": bool(c.feasible),
        "score": float_or_special(c.score),
    }


def _candidate_from_obj(obj: Any, what: str) -> Candidate:
    from planner import Candidate

    if not isinstance(obj, dict):
        raise CodecError("bad_type", f"{what} must be an object")
    check_keys(obj, {"base_pose", "T_world_cam", "feasible", "score"}, set(), what)
    pose = as_float_array(obj["base_pose"], (3,), f"{what}.base_pose", MAX_ABS_COORD_M)
    T = as_float_array(obj["T_world_cam"], (16,), f"{what}.T_world_cam", MAX_ABS_COORD_M).reshape(4, 4)
    return Candidate(
        base_pose=(float(pose[0]), float(pose[1]), float(pose[2])),
        T_world_cam=T,
        feasible=as_bool(obj["feasible"], f"{what}.feasible"),
        score=parse_float_or_special(obj["score"], f"{what}.score"),
    )


@dataclass(frozen=True)
class JointInfo:
    """A joint plan's part of a reply: the ``team`` that was planned (robots whose requests came),
    the planning ``order`` (robot ids), this robot's ``rank`` in it, the ``joint_score`` (sum of the
    marginal scores; nan unscored), this robot's ``single_score`` alone, and the teammates ``missing``
    (named in the request, no request within the planner's wait)."""

    team: tuple[str, ...]
    order: tuple[str, ...]
    rank: int
    joint_score: float
    single_score: float
    missing: tuple[str, ...] = ()


def _joint_to_obj(j: JointInfo) -> dict[str, Any]:
    return {
        "team": list(j.team),
        "order": list(j.order),
        "rank": int(j.rank),
        "joint_score": float_or_special(j.joint_score),
        "single_score": float_or_special(j.single_score),
        "missing": list(j.missing),
    }


def _ids(obj: Any, what: str) -> tuple[str, ...]:
    if not isinstance(obj, list) or len(obj) > MAX_TEAM:
        raise CodecError("bad_type", f"{what} must be a list of at most {MAX_TEAM} robot ids")
    return tuple(check_id(as_str(r, what, 128), what, allow_wildcard=False) for r in obj)


def _joint_from_obj(obj: Any) -> JointInfo:
    if not isinstance(obj, dict):
        raise CodecError("bad_type", "joint must be an object")
    keys = {"team", "order", "rank", "joint_score", "single_score", "missing"}
    check_keys(obj, keys, set(), "joint")
    return JointInfo(
        team=_ids(obj["team"], "joint.team"),
        order=_ids(obj["order"], "joint.order"),
        rank=as_int(obj["rank"], "joint.rank", 0, MAX_TEAM - 1),
        joint_score=parse_float_or_special(obj["joint_score"], "joint.joint_score"),
        single_score=parse_float_or_special(obj["single_score"], "joint.single_score"),
        missing=_ids(obj["missing"], "joint.missing"),
    )


def encode_plan_reply(result: PlanResult, joint: JointInfo | None = None) -> bytes:
    """JSON of a ``planner.PlanResult`` (every field; floats exact), with ``joint`` for a robot of a
    joint plan (absent for a single-robot plan: its bytes are the ones it always had)."""
    policy = result.policy.value if hasattr(result.policy, "value") else str(result.policy)
    samples = np.asarray(result.samples, dtype=float).reshape(-1, 3)[:MAX_PLAN_SAMPLES]
    obj: dict[str, Any] = {
        "v": WIRE_VERSION,
        "kind": "plan_reply",
        "best": _candidate_to_obj(result.best),
        "best_index": int(result.best_index),
        "expected_score": float_or_special(result.expected_score),
        "candidates": [_candidate_to_obj(c) for c in result.candidates],
        "timing_ms": {str(k): float(v) for k, v in result.timing_ms.items()},
        "degraded": bool(result.degraded),
        "degraded_reason": str(result.degraded_reason),
        "policy": policy,
        "n_samples": int(result.n_samples),
    }
    if len(samples):
        obj["samples"] = samples.tolist()
    if joint is not None:
        obj["joint"] = _joint_to_obj(joint)
    return dump_json(obj)


def decode_plan_reply(payload: Any, *, max_bytes: int = MAX_PLAN_REPLY_BYTES) -> PlanResult:
    """A ``planner.PlanResult``; an error payload raises ``PlanRemoteError`` with the planner's reason."""
    return decode_plan_reply_joint(payload, max_bytes=max_bytes)[0]


def decode_plan_reply_joint(
    payload: Any, *, max_bytes: int = MAX_PLAN_REPLY_BYTES
) -> tuple[PlanResult, JointInfo | None]:
    """``decode_plan_reply`` and the reply's joint part (None: a single-robot reply)."""
    from planner import PlanResult

    obj = load_json_object(payload, max_bytes)
    check_version(obj, "plan reply")
    if obj.get("kind") == "error":
        raise PlanRemoteError(_error_reason(obj))
    check_kind(obj, "plan_reply")
    check_keys(
        obj,
        {
            "v",
            "kind",
            "best",
            "best_index",
            "expected_score",
            "candidates",
            "timing_ms",
            "degraded",
            "degraded_reason",
            "policy",
            "n_samples",
        },
        {"joint", "samples"},
        "plan reply",
    )
    joint = _joint_from_obj(obj["joint"]) if "joint" in obj else None  # malformed: the reply is refused
    cands = obj["candidates"]
    if not isinstance(cands, list):
        raise CodecError("bad_type", "candidates must be a list")
    if len(cands) > MAX_CANDIDATES:
        raise CodecError("too_large", f"more than {MAX_CANDIDATES} candidates")
    candidates = tuple(_candidate_from_obj(c, f"candidates[{i}]") for i, c in enumerate(cands))
    best_index = as_int(obj["best_index"], "best_index", -1, len(candidates) - 1)
    timing = obj["timing_ms"]
    if not isinstance(timing, dict) or len(timing) > 64:
        raise CodecError("bad_type", "timing_ms must be an object of at most 64 stages")
    timing_ms = {as_str(k, "timing stage", 64): as_float(v, f"timing_ms.{k}") for k, v in timing.items()}
    result = PlanResult(
        best=_candidate_from_obj(obj["best"], "best"),
        best_index=best_index,
        expected_score=parse_float_or_special(obj["expected_score"], "expected_score"),
        candidates=candidates,
        timing_ms=timing_ms,
        degraded=as_bool(obj["degraded"], "degraded"),
        degraded_reason=as_str(obj["degraded_reason"], "degraded_reason", 1024),
        policy=as_str(obj["policy"], "policy", 32),
        n_samples=as_int(obj["n_samples"], "n_samples"),
        samples=_samples_from_obj(obj.get("samples", [])),
    )
    return result, joint


def _samples_from_obj(rows: Any) -> np.ndarray:
    """The reply's ``samples`` (S, 3), S <= ``MAX_PLAN_SAMPLES``, read-only."""
    if not isinstance(rows, list):
        raise CodecError("bad_type", "samples must be a list of [x_m, y_m, yaw_rad]")
    if len(rows) > MAX_PLAN_SAMPLES:
        raise CodecError("too_large", f"more than {MAX_PLAN_SAMPLES} samples")
    out = as_float_array(rows, (len(rows), 3), "samples", MAX_ABS_COORD_M) if rows else np.zeros((0, 3))
    out.setflags(write=False)
    return out


# ---------------------------------------------------------------------------------------------- errors
def encode_error(reason: str) -> bytes:
    """``{"v", "kind": "error", "reason"}``: a reply instead of a result (also a ``reply_err`` payload)."""
    return dump_json({"v": WIRE_VERSION, "kind": "error", "reason": str(reason)[:1024]})


def encode_plan_error(reason: str) -> bytes:
    """The planner's error reply; ``decode_plan_reply`` turns it into ``PlanRemoteError(reason)``."""
    return encode_error(reason)


def _error_reason(obj: dict[str, Any]) -> str:
    check_keys(obj, {"v", "kind", "reason"}, set(), "error reply")
    return as_str(obj["reason"], "reason", 1024)


def decode_error(payload: Any, *, max_bytes: int = MAX_JSON_BYTES) -> str:
    """The reason of an error payload (``CodecError`` if the payload is not one)."""
    obj = load_json_object(payload, max_bytes)
    check_version(obj, "error reply")
    check_kind(obj, "error")
    return _error_reason(obj)


# ---------------------------------------------------------------------------------------------- plan log
@dataclass(frozen=True)
class PlanLog:
    """What the planner chose for one answered plan, with the request as it came (``plan/log``): what a
    recording needs to ask the same question again on replay."""

    frames: int
    request: PlanRequest
    episode_id: str
    best_index: int
    base_pose: tuple[float, float, float]
    expected_score: float | None  # None: not finite
    degraded: bool


_PLAN_LOG_KEYS = {"v", "kind", "frames", "request", "best_index", "base_pose", "expected_score", "degraded"}


def encode_plan_log(log: PlanLog) -> bytes:
    """JSON ``{"v", "kind": "plan_log", "frames", "request", "best_index", "base_pose", "expected_score",
    "degraded"}`` (``json.dumps``' default separators: the bytes recordings already hold)."""
    score = log.expected_score
    obj = {
        "v": WIRE_VERSION,
        "kind": "plan_log",
        "frames": log.frames,
        "request": json.loads(encode_plan_request(log.request, log.episode_id)),
        "best_index": int(log.best_index),
        "base_pose": [float(v) for v in log.base_pose],
        "expected_score": score if score is not None and math.isfinite(score) else None,
        "degraded": bool(log.degraded),
    }
    return json.dumps(obj).encode()


def decode_plan_log(payload: Any, *, max_bytes: int = MAX_JSON_BYTES) -> PlanLog:
    """The plan log (``CodecError`` for anything else)."""
    obj = load_json_object(payload, max_bytes)
    check_version(obj, "plan log")
    check_kind(obj, "plan_log")
    check_keys(obj, _PLAN_LOG_KEYS, set(), "plan log")
    if not isinstance(obj["request"], dict):
        raise CodecError("bad_type", "plan log request must be an object")
    request, episode_id = decode_plan_request(dump_json(obj["request"]))
    pose = as_float_array(obj["base_pose"], (3,), "base_pose", MAX_ABS_COORD_M)
    score = obj["expected_score"]
    return PlanLog(
        frames=as_int(obj["frames"], "frames"),
        request=request,
        episode_id=episode_id,
        best_index=as_int(obj["best_index"], "best_index", 0, MAX_CANDIDATES),
        base_pose=(float(pose[0]), float(pose[1]), float(pose[2])),
        expected_score=None if score is None else as_float(score, "expected_score"),
        degraded=as_bool(obj["degraded"], "degraded"),
    )
