"""``belief/at`` answers of the estimator service: the belief of one target at a time, or a clear refusal.

An unusable time is refused before any arithmetic (``bad_parameter``: not a number, NaN, inf, negative;
``out_of_range``: more than ``max_predict_s`` past the latest fix, or a prediction that would not be
finite), so every query gets a reply, never a traceback and never silence.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from bridge.errors import CodecError
from bridge.wire import codecs
from bridge.wire.keys import Keys
from estimator import TimeOrderError
from estimator.belief import Belief


def parse_time_parameter(raw: str) -> float:
    """The ``t`` query parameter as a finite float >= 0 (decimal or exponent notation, as ``repr`` writes)."""
    text = str(raw).strip()
    if len(text) > 64:
        raise CodecError("bad_parameter", "t is too long")
    try:
        t = float(text)
    except ValueError:
        raise CodecError("bad_parameter", f"t={text!r} is not a number") from None
    if not math.isfinite(t):
        raise CodecError("bad_parameter", f"t={text!r} is not finite")
    if t < 0.0:
        raise CodecError("bad_parameter", f"t={text!r} is negative")
    return t


def answer(keys: Keys, smoothers: Any, key: str, parameters: Any, max_predict_s: float) -> Belief:
    """The belief a ``belief/at`` query on ``key`` asks for; ``smoothers.get(target_id)`` gives the
    target's track (with ``.smoother``) or None. Raises ``CodecError`` with the refusal's reason."""
    target_id = keys.parse_target(key)
    if key != keys.belief_at(target_id):
        raise CodecError("bad_key", f"{key!r} is not a belief/at key")
    track = smoothers.get(target_id)
    latest = None if track is None else track.smoother.latest
    if latest is None:
        raise CodecError("unknown_target", f"no belief of target {target_id!r}")
    raw = parameters.get("t")
    if raw is None:
        return latest  # type: ignore[no-any-return]
    t = parse_time_parameter(raw)
    if t - latest.t > max_predict_s:
        raise CodecError(
            "out_of_range",
            f"t={t!r} is {t - latest.t:.6g} s past the latest fix (t={latest.t!r}); the limit is "
            f"{max_predict_s:g} s",
        )
    try:
        belief: Belief = track.smoother.predict(t)
    except TimeOrderError as exc:
        raise CodecError("time_order", str(exc)) from None
    if not (np.all(np.isfinite(belief.mean)) and np.all(np.isfinite(belief.cov))):
        raise CodecError("out_of_range", f"the prediction to t={t!r} is not finite")
    return belief


class QueryStage:
    """Answers ``belief/at`` queries from the loop thread: the belief, or a refusal with its reason."""

    def __init__(self, keys: Keys, tracks: Any, counters: Any, rlog: Any, max_predict_s: float) -> None:
        self.keys = keys
        self.tracks = tracks
        self.counters = counters
        self.rlog = rlog
        self.max_predict_s = max_predict_s

    def handle(self, query: Any) -> None:
        self.counters.incr("queries")
        with query:  # finalize now, or the querier waits for its timeout
            try:
                belief = answer(
                    self.keys, self.tracks, str(query.key_expr), query.parameters, self.max_predict_s
                )
                payload = codecs.encode_belief_single(belief)
            except CodecError as exc:
                self.counters.reject(exc.reason, prefix="queries_")
                self.rlog.warning(
                    f"queries_{exc.reason}",
                    "estimator: belief/at query %.160s rejected: %s",
                    query.selector,
                    exc,
                )
                query.reply_err(codecs.encode_error(str(exc)), encoding="application/json")
                return
            query.reply(str(query.key_expr), payload, encoding=codecs.BELIEF_ENCODING)
            self.counters.incr("queries_ok")

    def refuse(self, query: Any, why: str) -> None:
        """Finalize ``query`` with a refusal now (the querier gets it at once, not at its timeout)."""
        with query:
            query.reply_err(codecs.encode_error(why))
