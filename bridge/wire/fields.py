"""Strict JSON reading and field validation shared by the codecs.

Every failure is a ``CodecError`` with a stable ``reason`` slug; no other exception type escapes a
decoder. Floats travel as Python ``repr`` text (what ``json`` writes), which round-trips bit-exactly.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from bridge.errors import CodecError

WIRE_VERSION = 1
MAX_JSON_BYTES = 64 * 1024
#: Magnitude bounds that keep downstream arithmetic (covariance propagation, squares) finite.
MAX_ABS_TIME_S = 1e12
MAX_ABS_COORD_M = 1e9
MAX_ABS_VALUE = 1e150


#: encodings a bridge sets on raw samples (zenoh-bridge-ros2dds sets none): CDR if the header says so
NO_ENCODING = ("", "zenoh/bytes", "application/octet-stream")
_CDR_HEADERS = (b"\x00\x00\x00\x00", b"\x00\x01\x00\x00")  # CDR / CDR_LE encapsulation


def resolve_encoding(payload: Any, encoding: str, cdr_encoding: str, what: str) -> str:
    """``encoding``, or ``cdr_encoding`` for a sample with no encoding whose CDR header says so."""
    enc = str(encoding)
    if enc.split(";")[0] not in NO_ENCODING:
        return enc
    head = bytes(payload[:4]) if isinstance(payload, bytes | bytearray | memoryview) else b""
    if head not in _CDR_HEADERS:
        raise CodecError("bad_encoding", f"{what} encoded {enc!r:.40} is not CDR (header {head!r})")
    return cdr_encoding


def _reject_constant(name: str) -> float:
    raise CodecError("non_finite", f"JSON constant {name} is not allowed")


def _strict_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise CodecError("non_finite", f"JSON number {text[:40]} overflows a float64")
    return value


def as_bytes(payload: Any, max_bytes: int) -> bytes:
    """``payload`` as ``bytes`` (accepts bytes-like and ``zenoh.ZBytes``), bounded by ``max_bytes``.

    The length is checked before anything is copied (a ``ZBytes`` knows its length)."""
    size = len(payload) if hasattr(payload, "__len__") and not isinstance(payload, str) else None
    if size is not None and size > max_bytes:
        raise CodecError("too_large", f"payload of {size} bytes exceeds the limit of {max_bytes}")
    if isinstance(payload, bytes | bytearray | memoryview):
        data = bytes(payload)
    elif hasattr(payload, "to_bytes") and not isinstance(payload, int | bool):
        data = bytes(payload.to_bytes())
    else:
        raise CodecError("bad_type", f"payload must be bytes, got {type(payload).__name__}")
    if len(data) > max_bytes:
        raise CodecError("too_large", f"payload of {len(data)} bytes exceeds the limit of {max_bytes}")
    return data


def load_json_object(payload: Any, max_bytes: int = MAX_JSON_BYTES) -> dict[str, Any]:
    """Parse a UTF-8 JSON object strictly: no NaN/Infinity, no overflowing numbers, a dict at the top."""
    data = as_bytes(payload, max_bytes)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise CodecError("bad_encoding", "payload is not UTF-8 text") from None
    try:
        obj = json.loads(text, parse_constant=_reject_constant, parse_float=_strict_float)
    except CodecError:
        raise
    except (ValueError, RecursionError) as exc:
        # ValueError covers JSONDecodeError and over-long integer literals.
        raise CodecError("not_json", f"payload is not valid JSON ({type(exc).__name__})") from None
    if not isinstance(obj, dict):
        raise CodecError("bad_type", f"payload must be a JSON object, got {type(obj).__name__}")
    return obj


def dump_json(obj: dict[str, Any]) -> bytes:
    """Compact JSON with exact (repr) floats; a non-finite float is a ``CodecError``."""
    try:
        return json.dumps(obj, allow_nan=False, separators=(",", ":")).encode("utf-8")
    except ValueError:
        raise CodecError("non_finite", "cannot encode a NaN or infinite value") from None


def check_keys(obj: dict[str, Any], required: set[str], optional: set[str], what: str) -> None:
    """Every required key present and nothing unknown."""
    missing = required - obj.keys()
    if missing:
        raise CodecError("missing_field", f"{what} lacks {sorted(missing)}")
    unknown = obj.keys() - required - optional
    if unknown:
        raise CodecError("unknown_field", f"{what} has unknown field(s) {sorted(unknown)[:5]}")


def check_version(obj: dict[str, Any], what: str, required: bool = True) -> None:
    """``obj["v"]`` must be ``WIRE_VERSION`` (an absent ``v`` is accepted when not ``required``)."""
    if "v" not in obj:
        if required:
            raise CodecError("missing_field", f"{what} lacks the version field 'v'")
        return
    v = obj["v"]
    if isinstance(v, bool) or not isinstance(v, int) or v != WIRE_VERSION:
        raise CodecError("bad_version", f"{what} has wire version {v!r:.40}, this node speaks {WIRE_VERSION}")


def check_kind(obj: dict[str, Any], kind: str) -> None:
    """``obj["kind"] == kind`` so one message type is never mistaken for another."""
    got = obj.get("kind")
    if got != kind:
        raise CodecError("bad_type", f"expected a {kind!r} message, got kind {got!r:.40}")


def as_float(value: Any, name: str, limit: float = MAX_ABS_VALUE) -> float:
    """A finite JSON number (int or float, not bool) with ``|value| <= limit``."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CodecError("bad_type", f"{name} must be a number, got {type(value).__name__}")
    try:
        f = float(value)
    except OverflowError:
        raise CodecError("non_finite", f"{name} overflows a float64") from None
    if not math.isfinite(f):
        raise CodecError("non_finite", f"{name} is not finite")
    if abs(f) > limit:
        raise CodecError("out_of_range", f"{name}={f!r} exceeds |{limit:g}|")
    return f


def as_int(value: Any, name: str, lo: int = 0, hi: int = 2**63 - 1) -> int:
    """A JSON integer (not bool) within ``[lo, hi]``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise CodecError("bad_type", f"{name} must be an integer, got {type(value).__name__}")
    if not lo <= value <= hi:
        raise CodecError("out_of_range", f"{name} must lie in [{lo}, {hi}]")
    return value


def as_str(value: Any, name: str, max_len: int = 256) -> str:
    """A JSON string of at most ``max_len`` characters."""
    if not isinstance(value, str):
        raise CodecError("bad_type", f"{name} must be a string, got {type(value).__name__}")
    if len(value) > max_len:
        raise CodecError("too_large", f"{name} is longer than {max_len} characters")
    return value


def as_bool(value: Any, name: str) -> bool:
    """A JSON boolean."""
    if not isinstance(value, bool):
        raise CodecError("bad_type", f"{name} must be true or false, got {type(value).__name__}")
    return value


def as_float_array(value: Any, shape: tuple[int, ...], name: str, limit: float = MAX_ABS_VALUE) -> np.ndarray:
    """A (nested) JSON list of finite numbers of exactly ``shape``, as a float64 array."""

    def walk(v: Any, dims: tuple[int, ...], where: str) -> list[Any]:
        if not isinstance(v, list):
            raise CodecError("bad_shape", f"{where} must be a list of {dims[0]}")
        if len(v) != dims[0]:
            raise CodecError("bad_shape", f"{where} must have {dims[0]} entries, got {len(v)}")
        if len(dims) == 1:
            return [as_float(x, f"{where}[{i}]", limit) for i, x in enumerate(v)]
        return [walk(x, dims[1:], f"{where}[{i}]") for i, x in enumerate(v)]

    return np.array(walk(value, shape, name), dtype=float).reshape(shape)


def float_or_special(value: float) -> float | str:
    """A float for JSON, with NaN/inf spelled as the strings "nan", "inf", "-inf" (used for scores)."""
    f = float(value)
    return f if math.isfinite(f) else repr(f)


def parse_float_or_special(value: Any, name: str) -> float:
    """Inverse of ``float_or_special``."""
    if isinstance(value, str):
        if value not in ("nan", "inf", "-inf"):
            raise CodecError("bad_type", f"{name} string must be 'nan', 'inf' or '-inf'")
        return float(value)
    return as_float(value, name, limit=math.inf)
