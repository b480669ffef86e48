"""The estimator's track checkpoints: an outage longer than the sources' caches does not restart a track
from nothing.

Every ``every_s`` seconds (and when the service stops) each track's last accepted fixes
(``estimator.track.Track.recent``: what the service already keeps to rebuild a track), its belief
count and the seq bookkeeping of its sources are written to ``<state_dir>/tracks.ckpt``: a
versioned JSON document with the smoother config's fingerprint and a SHA-256, written atomically
(``mapping.checkpoint.write_atomic``). At start, before subscribing, the tracks are rebuilt from it: a
fresh smoother fed those fixes in time order, the sources' seqs restored (so the fixes the caches send
again are refused as duplicates, never fused twice). A torn file, another format version or another
smoother config is refused with one line (``checkpoint.rejected.<reason>``): a clean start.

What is not restored: the prior the smoother had marginalized from fixes older than those kept (the
rebuilt track is less certain than the lost one was, never wrong about what it fused) and pose
measurements (a track that tracked map poses starts pose tracking again with the next pose).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from bridge.nodes.counters import Counters
from bridge.nodes.estimator_tracks import Target
from estimator.measurements import Fix
from estimator.track import Stamped, Track

log = logging.getLogger(__name__)

FORMAT = "mua-nbv/estimator-tracks"
VERSION = 1


class TrackCheckpointError(ValueError):
    """A checkpoint refused; ``reason``: ``torn``, ``foreign``, ``version`` or ``config``."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(f"{reason}: {message}")
        self.reason = reason


def fingerprint(smoother_config: Any) -> str:
    """The smoother settings a track's state depends on, as one canonical string."""
    return json.dumps(dataclasses.asdict(smoother_config), sort_keys=True, default=str)


def _fix_doc(m: Stamped) -> list[Any]:
    f = m.fix
    cov = None if f.cov is None else np.asarray(f.cov).ravel().tolist()
    return [m.t_s, [float(v) for v in f.xy], f.sigma_m, cov]


def _fix_of(d: list[Any]) -> Stamped:
    t, xy, sigma, cov = d
    fix = Fix(
        xy=np.array(xy, dtype=float),
        sigma_m=float(sigma),
        cov=None if cov is None else np.array(cov, dtype=float).reshape(2, 2),
    )
    return Stamped(float(t), fix)


def encode(tracks: list[Target], smoother_config: Any) -> bytes:
    """The checkpoint bytes of ``tracks``: a SHA-256 line, then the JSON document."""
    body = {
        "format": FORMAT,
        "version": VERSION,
        "fingerprint": fingerprint(smoother_config),
        "tracks": [
            {
                "target_id": tr.target_id,
                "seq": tr.seq,
                "fixes": [_fix_doc(f) for f in tr.track.recent],
                "sources": {s: tr.track.seqs.export(s) for s in tr.track.seqs.sources()},
            }
            for tr in tracks
        ],
    }
    raw = json.dumps(body, sort_keys=True).encode("utf-8")
    return hashlib.sha256(raw).hexdigest().encode("ascii") + b"\n" + raw


def decode(data: bytes, smoother_config: Any) -> list[dict[str, Any]]:
    """The saved tracks; ``TrackCheckpointError`` (reason torn / foreign / version / config) if refused."""
    digest, sep, raw = data.partition(b"\n")
    if not sep or hashlib.sha256(raw).hexdigest().encode("ascii") != digest:
        raise TrackCheckpointError("torn", "checksum mismatch (truncated or corrupt)")
    try:
        body = json.loads(raw)
    except ValueError as exc:
        raise TrackCheckpointError("torn", f"unreadable ({exc})") from exc
    if not isinstance(body, dict) or body.get("format") != FORMAT:
        raise TrackCheckpointError("foreign", "not an estimator track checkpoint")
    if body.get("version") != VERSION:
        raise TrackCheckpointError(
            "version", f"format version {body.get('version')!r}, this build reads {VERSION}"
        )
    if body.get("fingerprint") != fingerprint(smoother_config):
        raise TrackCheckpointError("config", "made with other smoother settings")
    return list(body.get("tracks", []))


class TrackCheckpoints:
    """``state_dir`` None: off (every method is a no-op)."""

    def __init__(self, state_dir: str | Path | None, every_s: float, counters: Counters) -> None:
        self.path = None if state_dir is None else Path(state_dir) / "tracks.ckpt"
        self.every_s = every_s
        self.counters = counters
        self._next = time.monotonic() + every_s
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)

    def restore(self, fixes: Any) -> None:
        """Rebuild the saved tracks into ``fixes`` (the service's ``FixStage``) before subscribing."""
        if self.path is None or not self.path.exists():
            return
        try:
            saved = decode(self.path.read_bytes(), fixes.smoother_config)
            adopted = [self._adopt(fixes, doc) for doc in saved]
        except (TrackCheckpointError, OSError, ValueError, TypeError, KeyError) as exc:
            reason = getattr(exc, "reason", "unreadable")
            self.counters.reject(reason, prefix="checkpoint.")
            log.warning("estimator: checkpoint %s refused (%s); tracks start from nothing", self.path, exc)
            return
        for target in adopted:  # only once every saved track was rebuilt: all or nothing
            if target is not None:
                fixes.tracks.add(target)
        self.counters.incr("checkpoint.restored", len(saved))
        log.info("estimator: %d track(s) restored from %s", len(saved), self.path)

    def _adopt(self, fixes: Any, doc: dict[str, Any]) -> Target | None:
        recent = [_fix_of(d) for d in doc["fixes"]]
        if not recent:
            return None
        track = Track(fixes.smoother_config, fixes.policy)
        smoother, _ = track.fresh(recent)
        track.restart(smoother, recent)
        for source, state in doc["sources"].items():
            if state is not None:
                track.seqs.restore(source, int(state[0]), [int(h) for h in state[1]])
        target = fixes.outputs.open(str(doc["target_id"]), track)
        target.seq = int(doc["seq"])
        return target

    def maybe_save(self, fixes: Any, force: bool = False) -> None:
        """Write the tracks of ``fixes`` (the ``FixStage``) when ``every_s`` is due, or now: ``force``."""
        if self.path is None or not (force or time.monotonic() >= self._next):
            return
        self._next = time.monotonic() + self.every_s
        from mapping.checkpoint import write_atomic

        t0 = time.perf_counter()
        try:
            write_atomic(self.path, encode(fixes.tracks.values(), fixes.smoother_config))
        except OSError as exc:
            self.counters.incr("checkpoint.write_failed")
            log.warning("estimator: track checkpoint not written: %s", exc)
            return
        self.counters.incr("checkpoint.saved")
        self.counters.incr("checkpoint.ms", round(1000 * (time.perf_counter() - t0)))
