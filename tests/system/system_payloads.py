"""Malformed payloads for the planner's input keys, and a small valid synthetic depth frame.

Each generator cycles through kinds of damage (random bytes, truncation, wrong magic / version / kind,
missing and unknown fields, non-finite and out-of-range values, wrong shapes) and checks with the
real decoder that every payload it returns is indeed rejected, so the test cannot pass on payloads
that happen to be valid.
"""

from __future__ import annotations

import json
import struct

import numpy as np

from bridge.errors import CodecError
from bridge.wire import codecs
from estimator.belief import Belief
from mapping.camera import Camera
from mapping.geometry import planar_T
from sim.ports import DepthFrame, PlanRequest

_HEADER = struct.Struct("<4sHHIIqd9d16d")


def synthetic_frame(t_s: float, object_xy: tuple[float, float], seq: int = 0) -> DepthFrame:
    """A depth frame of a flat 0.6 m square 1.7 m in front of a camera looking along +y at ``object_xy``."""
    cam = Camera()
    T_world_cam = planar_T(object_xy[0], object_xy[1] - 1.7, np.pi / 2) @ cam.T_base_cam
    depth = np.zeros((cam.height, cam.width), dtype=np.float32)
    half = int(0.3 / 1.7 * cam.fx)
    cy, cx = int(cam.cy), int(cam.cx)
    depth[cy - half : cy + half, cx - half : cx + half] = 1.7
    return DepthFrame(t_s=t_s, depth_m=depth, K=cam.K, T_world_cam=T_world_cam, seq=seq)


def _must_fail(decode, payload: bytes) -> bytes:  # type: ignore[no-untyped-def]
    try:
        decode(payload)
    except CodecError:
        return payload
    raise AssertionError(f"generator produced a valid payload: {payload[:80]!r}")


def bad_depth_payloads(rng: np.random.Generator, n: int) -> list[bytes]:
    frame = synthetic_frame(1.0, (0.0, 0.0))
    K_small = np.diag([0.1, 0.1, 1.0]) @ frame.K  # the same camera at a tenth of the resolution
    small = DepthFrame(
        t_s=1.0, depth_m=frame.depth_m[::10, ::10].copy(), K=K_small, T_world_cam=frame.T_world_cam
    )
    base = bytearray(codecs.encode_depth(small))
    h = _HEADER.size
    out: list[bytes] = []
    for i in range(n):
        kind = i % 10
        b = bytearray(base)
        if kind == 0:
            b = bytearray(rng.bytes(int(rng.integers(0, 200))))
        elif kind == 1:
            b = b[: int(rng.integers(0, len(b) - 1))]
        elif kind == 2:
            b[0:4] = b"XXXX"
        elif kind == 3:
            b[4:6] = struct.pack("<H", int(rng.integers(2, 60000)))
        elif kind == 4:
            b[32:40] = struct.pack("<d", float("nan"))  # K[0, 0]
        elif kind == 5:
            b[104:112] = struct.pack("<d", 1.0 + rng.uniform(0.1, 5.0))  # T[0, 0]: not a rotation
        elif kind == 6:
            pix = int(rng.integers(0, (len(b) - h) // 4))
            b[h + 4 * pix : h + 4 * pix + 4] = struct.pack("<f", -float(rng.uniform(0.1, 3.0)))
        elif kind == 7:
            b += rng.bytes(int(rng.integers(1, 64)))
        elif kind == 8:
            b = bytearray(json.dumps({"t": 1.0, "depth": [1, 2]}).encode())
        else:
            b[12:16] = struct.pack("<I", 0)  # width 0
        out.append(_must_fail(codecs.decode_depth, bytes(b)))
    return out


def _belief_obj(target_id: str = "fuzz") -> dict:  # type: ignore[type-arg]
    b = Belief(t=1.0, mean=np.array([0.0, 0.0, 0.5, 0.0]), cov=np.eye(4) * 0.01, q_c=0.01)
    msg = codecs.BeliefMsg(current=b, predicted=b.predict(2.0), seq=1, backend="isam2", target_id=target_id)
    return json.loads(codecs.encode_belief(msg))


def bad_belief_payloads(rng: np.random.Generator, n: int) -> list[bytes]:
    """Rejected by ``decode_belief`` (kinds 0-8) or by the node (kind 9: target id differs from the key)."""
    out: list[bytes] = []
    for i in range(n):
        kind = i % 10
        obj = _belief_obj()
        if kind == 0:
            out.append(_must_fail(codecs.decode_belief, rng.bytes(int(rng.integers(0, 300)))))
            continue
        if kind == 1:
            out.append(_must_fail(codecs.decode_belief, b"[1, 2, 3]"))
            continue
        if kind == 2:
            del obj[["current", "predicted", "seq", "target_id", "kind"][int(rng.integers(0, 5))]]
        elif kind == 3:
            obj["surprise"] = 1
        elif kind == 4:
            raw = json.dumps(obj, separators=(",", ":")).replace('"mean":[0.0', '"mean":[NaN', 1).encode()
            out.append(_must_fail(codecs.decode_belief, raw))
            continue
        elif kind == 5:
            obj["v"] = int(rng.integers(2, 100))
        elif kind == 6:
            obj["current"]["cov"][0][1] = float(rng.uniform(0.5, 1.0))  # not symmetric
        elif kind == 7:
            obj["current"]["mean"] = obj["current"]["mean"][:3]
        elif kind == 8:
            obj["current"]["t"] = "yesterday"
        else:
            obj = _belief_obj(target_id="someone-else")
            out.append(json.dumps(obj).encode())  # decodes, but does not belong to key .../fuzz/belief
            continue
        out.append(_must_fail(codecs.decode_belief, json.dumps(obj).encode()))
    return out


def bad_plan_payloads(rng: np.random.Generator, n: int) -> list[tuple[bytes | None, bytes | None]]:
    """(payload, attachment) pairs the planner must answer with an error reply."""
    good = PlanRequest(t_s=1.0, dt_s=1.0, robot_pose=(0.0, -1.7, 1.57), limits=(1.0, 1.57), rng_seed=1)
    base = json.loads(codecs.encode_plan_request(good, "fuzz"))
    out: list[tuple[bytes | None, bytes | None]] = []
    for i in range(n):
        kind = i % 10
        obj = json.loads(json.dumps(base))
        if kind == 0:
            out.append((_must_fail(codecs.decode_plan_request, rng.bytes(int(rng.integers(0, 300)))), None))
            continue
        if kind == 1:
            out.append((None, None))  # no payload at all
            continue
        if kind == 2:
            out.append(
                (json.dumps(base).encode(), b"frames=" + rng.bytes(3))
            )  # valid request, bad attachment
            continue
        if kind == 3:
            obj["kind"] = "plan_reply"
        elif kind == 4:
            del obj[["t_s", "dt_s", "robot_pose", "limits", "rng_seed"][int(rng.integers(0, 5))]]
        elif kind == 5:
            obj["dt_s"] = -float(rng.uniform(0.0, 5.0))
        elif kind == 6:
            obj["robot_pose"] = [0.0, 1.0]
        elif kind == 7:
            obj["policy"] = "telepathy"
        elif kind == 8:
            obj["v"] = 99
        else:
            obj["rng_seed"] = -int(rng.integers(1, 1000))
        out.append((_must_fail(codecs.decode_plan_request, json.dumps(obj).encode()), None))
    return out
