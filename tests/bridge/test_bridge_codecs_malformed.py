"""Malformed payloads on every input key -> ``CodecError`` with a reason, never another exception type.

Each key gets >= 1,000 hypothesis examples: random bytes, and valid payloads mutated one way (a field
deleted, replaced by a random JSON value, set to NaN or a huge number, an unknown field added, a wrong
version, truncated; binary frames with bad header fields, bad sizes or flipped bytes). Mutations that
cannot yield a valid message must raise; the others must either decode or raise ``CodecError``.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bridge.errors import CodecError
from bridge.wire import codecs
from estimator.belief import Belief
from sim.ports import DepthFrame, PlanRequest

FUZZ = settings(max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
REASONS = {
    "not_json",
    "missing_field",
    "non_finite",
    "bad_version",
    "bad_shape",
    "too_large",
    "bad_type",
    "bad_encoding",
    "bad_value",
    "out_of_range",
    "unknown_field",
    "bad_cdr",
    "bad_key",
}


def _belief(rng: np.random.Generator, t: float) -> Belief:
    A = rng.standard_normal((4, 4))
    return Belief(
        t=t,
        mean=rng.standard_normal(4),
        cov=A @ A.T + 0.01 * np.eye(4),
        q_c=0.01,
        prev_heading_rad=float(rng.uniform(-3, 3)),
        backend="isam2",
    )


def _valid_payloads() -> dict[str, list[bytes]]:
    rng = np.random.default_rng(7)
    out: dict[str, list[bytes]] = {
        k: [] for k in ("position", "cdr", "belief", "belief_at", "depth", "plan_request", "plan_reply")
    }
    for i in range(8):
        t = float(rng.uniform(0, 100))
        pos = codecs.PositionMsg(
            t=t,
            x=float(rng.normal()),
            y=float(rng.normal()),
            sigma=None if i % 2 else 0.1,
            seq=None if i % 3 else i,
            cov=None if i % 4 else (0.1, 0.005 * (i - 2), 0.01),
        )
        out["position"].append(codecs.encode_position(pos))
        out["cdr"].append(codecs.encode_position_cdr(pos))
        cur = _belief(rng, t)
        out["belief"].append(
            codecs.encode_belief(codecs.BeliefMsg(cur, cur.predict(t + 1.0), i, "isam2", f"ep{i}"))
        )
        out["belief_at"].append(codecs.encode_belief_single(cur))
        frame = DepthFrame(
            t_s=t,
            depth_m=rng.uniform(0, 3, (3 + i, 5)).astype(np.float32),
            K=np.array([[277.19, 0, 2.5], [0, 277.19, 1.5], [0, 0, 1]]),
            T_world_cam=np.eye(4),
            seq=i,
        )
        out["depth"].append(codecs.encode_depth(frame))
        req = PlanRequest(
            t_s=t,
            dt_s=1.0,
            robot_pose=(0.1, 0.2, 0.3),
            limits=(1.0, 0.8),
            rng_seed=i,
            iteration=i,
            policy=None if i % 2 else "mc",
        )
        out["plan_request"].append(codecs.encode_plan_request(req, f"ep{i}"))
        out["plan_reply"].append(codecs.encode_plan_reply(_plan_result(rng, i)))
    return out


def _plan_result(rng: np.random.Generator, i: int) -> Any:
    from planner import Candidate, PlanResult

    cands = tuple(
        Candidate(
            base_pose=(float(rng.normal()), float(rng.normal()), float(rng.uniform(-3, 3))),
            T_world_cam=np.eye(4),
            feasible=bool(k % 2),
            score=float("nan") if k % 3 == 0 else float(k),
        )
        for k in range(1 + i % 3)
    )
    return PlanResult(
        best=cands[-1],
        best_index=len(cands) - 1,
        expected_score=float(i),
        candidates=cands,
        timing_ms={"total": 1.5, "scoring": 0.5},
        degraded=bool(i % 2),
        degraded_reason="",
        policy="mc",
        n_samples=40,
        samples=rng.normal(size=(i % 3, 3)),  # none, one or two: the optional field fuzzed too
    )


VALID = _valid_payloads()
JSON_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=8),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4)
    ),
    max_leaves=8,
)


def _slots(obj: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Paths of every value inside a JSON document."""
    out: list[tuple[Any, ...]] = []
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else []
    for k, v in items:
        out.append((*path, k))
        out.extend(_slots(v, (*path, k)))
    return out


def _dicts(obj: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [path] if isinstance(obj, dict) else []
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else []
    for k, v in items:
        out.extend(_dicts(v, (*path, k)))
    return out


def _at(obj: Any, path: tuple[Any, ...]) -> Any:
    for k in path:
        obj = obj[k]
    return obj


class _Raw:
    """A JSON token written verbatim (NaN, Infinity, 400-digit numbers)."""

    def __init__(self, text: str) -> None:
        self.text = text


def _dump(obj: Any) -> bytes:
    if isinstance(obj, _Raw):
        return obj.text.encode()
    if isinstance(obj, dict):
        return b"{" + b",".join(json.dumps(k).encode() + b":" + _dump(v) for k, v in obj.items()) + b"}"
    if isinstance(obj, list):
        return b"[" + b",".join(_dump(v) for v in obj) + b"]"
    return json.dumps(obj).encode()


@st.composite
def mutated_json(draw: st.DrawFn, key: str | list[bytes]) -> tuple[bytes, bool]:
    """``(payload, must_fail)`` from the valid payloads of ``key`` (or the given list)."""
    base = draw(st.sampled_from(VALID[key] if isinstance(key, str) else key))
    kind = draw(
        st.sampled_from(
            ["bytes", "delete", "replace", "nan", "huge", "unknown", "version", "truncate", "array"]
        )
    )
    if kind == "bytes":
        return draw(st.binary(max_size=200)), True
    if kind == "truncate":
        return base[: draw(st.integers(0, len(base) - 1))], True
    obj = json.loads(base)
    if kind == "array":
        return _dump([obj]), True
    if kind == "version":
        obj["v"] = draw(
            st.integers().filter(lambda v: v != 1) | st.text(max_size=3) | st.just(True) | st.just(1.0)
        )
        return _dump(obj), True
    if kind == "unknown":
        path = draw(st.sampled_from(_dicts(obj)))
        _at(obj, path)["zz_unknown"] = {"nested": 1}
        return _dump(obj), True
    path = draw(st.sampled_from(_slots(obj)))
    parent, last = _at(obj, path[:-1]), path[-1]
    if kind == "delete":
        if isinstance(parent, list):
            del parent[last]
            # Fixed-length lists, or the candidates whose last one best_index points to here; a plan's
            # Monte Carlo samples are a list of any length (up to a bound).
            return _dump(obj), path[:-1] != ("samples",)
        del parent[last]
        return _dump(obj), False  # optional fields may go
    if kind == "nan":
        parent[last] = _Raw(draw(st.sampled_from(["NaN", "Infinity", "-Infinity", "1e999"])))
        return _dump(obj), True
    if kind == "huge":
        parent[last] = _Raw("9" * 400)
        return _dump(obj), True
    parent[last] = draw(JSON_VALUES)
    return _dump(obj), False


def _check(decode: Callable[[bytes], Any], payload: bytes, must_fail: bool) -> None:
    try:
        decode(payload)
    except CodecError as exc:
        assert exc.reason in REASONS and str(exc) and "\n" not in str(exc)
        return
    assert not must_fail, f"accepted a malformed payload: {payload[:120]!r}"


@FUZZ
@given(mutated_json("position"))
def test_position_json_key(case: tuple[bytes, bool]) -> None:
    _check(lambda p: codecs.decode_position(p, codecs.POSITION_JSON_ENCODING), *case)


@FUZZ
@given(
    st.sampled_from(VALID["cdr"]),
    st.binary(max_size=80),
    st.integers(0, 60),
    st.sampled_from(["cut", "flip", "raw"]),
)
def test_position_cdr_key(base: bytes, noise: bytes, at: int, kind: str) -> None:
    if kind == "raw":
        payload, must_fail = noise, False  # zero-ish bytes can form a valid PointStamped
    elif kind == "cut":
        payload, must_fail = base[: min(at, len(base) - 4)], True
    else:
        b = bytearray(base)
        for i, x in enumerate(noise[:4]):
            b[(at + i) % len(b)] ^= x | 1
        payload, must_fail = bytes(b), False
    _check(lambda p: codecs.decode_position(p, codecs.POSITION_CDR_ENCODING), payload, must_fail)


@FUZZ
@given(mutated_json("belief"))
def test_belief_key(case: tuple[bytes, bool]) -> None:
    _check(codecs.decode_belief, *case)


@FUZZ
@given(mutated_json("belief_at"))
def test_belief_at_reply(case: tuple[bytes, bool]) -> None:
    _check(codecs.decode_belief_single, *case)


@FUZZ
@given(mutated_json("plan_request"))
def test_plan_query_payload(case: tuple[bytes, bool]) -> None:
    _check(codecs.decode_plan_request, *case)


# Header: magic 0, version 4, reserved 6, h 8, w 12, seq 16, t 24, K 32.., T 104..
_FIELDS = {
    "magic": (0, "4s", b"XXXX"),
    "version": (4, "<H", 2),
    "h": (8, "<I", 0),
    "w": (12, "<I", 9999),
    "seq": (16, "<q", -1),
    "t": (24, "<d", float("nan")),
    "fx": (32, "<d", -1.0),
    "k20": (32 + 6 * 8, "<d", 0.5),
    "T00": (104, "<d", 2.0),
    "T30": (104 + 12 * 8, "<d", 1.0),
    "Ttx": (104 + 3 * 8, "<d", float("inf")),
}


@FUZZ
@given(
    st.sampled_from(VALID["depth"]),
    st.sampled_from(["bytes", "cut", "extend", "field", "flip", "negative"]),
    st.sampled_from(sorted(_FIELDS)),
    st.binary(min_size=1, max_size=64),
    st.integers(0, 10**6),
)
def test_depth_key(base: bytes, kind: str, field: str, noise: bytes, at: int) -> None:
    if kind == "bytes":
        payload, must_fail = noise, True
    elif kind == "cut":
        payload, must_fail = base[: at % len(base)], True
    elif kind == "extend":
        payload, must_fail = base + noise, True
    elif kind == "field":
        off, fmt, value = _FIELDS[field]
        b = bytearray(base)
        struct.pack_into(fmt, b, off, value)
        payload, must_fail = bytes(b), True
    elif kind == "negative":
        b = bytearray(base)
        struct.pack_into("<f", b, 232 + 4 * (at % ((len(base) - 232) // 4)), -0.5)
        payload, must_fail = bytes(b), True
    else:
        b = bytearray(base)
        b[at % len(b)] ^= noise[0] | 1
        payload, must_fail = bytes(b), False
    _check(codecs.decode_depth, payload, must_fail)


@FUZZ
@given(mutated_json("plan_reply"))
def test_plan_reply_payload(case: tuple[bytes, bool]) -> None:
    _check(codecs.decode_plan_reply, *case)


def test_plan_reply_payload_rejects_garbage_before_needing_the_planner() -> None:
    for payload in (
        b"",
        b"[]",
        b'{"v":2,"kind":"plan_reply"}',
        b'{"v":1,"kind":"belief"}',
        b"\xff\xfe",
        b"NaN",
    ):
        with pytest.raises(CodecError):
            codecs.decode_plan_reply(payload)


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"not json", "not_json"),
        (b"\xff", "bad_encoding"),
        (b"[1, 2]", "bad_type"),
        (b'{"t": 1, "x": 2}', "missing_field"),
        (b'{"t": NaN, "x": 2, "y": 3}', "non_finite"),
        (b'{"t": 1e999, "x": 2, "y": 3}', "non_finite"),
        (b'{"t": 1, "x": "2", "y": 3}', "bad_type"),
        (b'{"t": 1, "x": true, "y": 3}', "bad_type"),
        (b'{"t": 1, "x": 2, "y": 3, "v": 2}', "bad_version"),
        (b'{"t": 1, "x": 2, "y": 3, "speed": 3}', "unknown_field"),
        (b'{"t": 1, "x": 2, "y": 3, "sigma": 0}', "bad_value"),
        (b'{"t": 1, "x": 1e300, "y": 3}', "out_of_range"),
        (b'{"t": 1, "x": 2, "y": 3, "seq": -1}', "out_of_range"),
        (b'{"t": 1, "x": 2, "y": 3, "frame": ""}', "bad_value"),
        (b'{"t": 1, "x": 2, "y": 3, "cov": [0.01, 0.02, 0.01]}', "bad_value"),  # indefinite
        (b'{"t": 1, "x": 2, "y": 3, "cov": [0.0, 0.0, 0.01]}', "bad_value"),  # singular
        (b'{"t": 1, "x": 2, "y": 3, "cov": [-0.01, 0.0, -0.01]}', "bad_value"),
        (b'{"t": 1, "x": 2, "y": 3, "cov": [0.01, 0.0]}', "bad_shape"),
        (b'{"t": 1, "x": 2, "y": 3, "cov": [[0.01, 0.0], [0.0, 0.01]]}', "bad_shape"),
        (b'{"t": 1, "x": 2, "y": 3, "cov": 0.01}', "bad_shape"),
        (b'{"t": 1, "x": 2, "y": 3, "cov": [0.01, NaN, 0.01]}', "non_finite"),
        (b'{"t": 1, "x": 2, "y": 3, "cov": [0.01, 0.0, "0.01"]}', "bad_type"),
        (b'{"t": 1, "x": 2, "y": 3, "cov": [1e10, 0.0, 0.01]}', "out_of_range"),
        (b" " * (codecs.MAX_JSON_BYTES + 1), "too_large"),
    ],
)
def test_position_rejections_name_their_reason(payload: bytes, reason: str) -> None:
    with pytest.raises(CodecError) as e:
        codecs.decode_position(payload, codecs.POSITION_JSON_ENCODING)
    assert e.value.reason == reason


def test_size_limits_are_configurable() -> None:
    payload = VALID["depth"][0]
    with pytest.raises(CodecError) as e:
        codecs.decode_depth(payload, max_bytes=len(payload) - 1)
    assert e.value.reason == "too_large"
    assert codecs.decode_depth(payload, max_bytes=len(payload)).seq == 0


def test_a_payload_that_is_not_bytes_is_a_codec_error() -> None:
    for bad in (None, 3, "text", [1, 2]):
        with pytest.raises(CodecError) as e:
            codecs.decode_belief(bad)  # type: ignore[arg-type]
        assert e.value.reason == "bad_type"


def _fusion_payloads() -> list[bytes]:
    from bridge.wire.fusion import dropped_msg, encode_fusion, fusion_msg
    from mapping.geometry import planar_T
    from mapping.registration import RegistrationResult
    from mapping.voxel_map import IntegrateStats
    from planner.map_frame import FusionOutcome

    rng = np.random.default_rng(11)
    out = [encode_fusion(dropped_msg("r1", 3, 2.5, "no_belief", "p0"))]
    for i in range(6):
        reason = "" if i % 2 else "jump"
        reg = RegistrationResult(
            rng.normal(size=3), np.diag(rng.uniform(1e-5, 1e-3, 3)), 0.8, 0.003, 6, 4.2, 700, 650, reason,
            float("nan") if i % 3 == 0 else 1.5, 0.2,
        )
        stats = None if i == 4 else IntegrateStats(*(int(v) for v in rng.integers(0, 5000, 6)))
        fo = FusionOutcome(stats, planar_T(*rng.normal(size=3)), None if i == 5 else reg)
        status = "confirmed" if i % 2 else "none"
        out.append(encode_fusion(fusion_msg(f"ep{i}", i, float(i), fo, status, i if i % 2 else None, "p0")))
    return out


FUSION_VALID = _fusion_payloads()


@FUZZ
@given(mutated_json(FUSION_VALID))
def test_fusion_outcome_key(case: tuple[bytes, bool]) -> None:
    from bridge.wire.fusion import decode_fusion

    _check(decode_fusion, *case)
