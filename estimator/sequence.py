"""Per-source sequence numbers: duplicates refused, gaps counted, late arrivals filling a gap accepted.

A source is one publisher (the transport's id of it when the sample carries one, else the key it
published on) and numbers its fixes ``seq`` = 0, 1, 2, ... A seq above the highest seen opens a gap for
every number skipped (counted as missed until it arrives); a seq inside an open gap fills it; any other
seq at or below the highest seen is a duplicate. The first seq of a source opens no gap (a late joiner
cannot know what came before). Holes are remembered up to ``max_holes`` per source (older ones stay
counted as missed). A source identified only by its key that jumps far back (``restart_gap`` below the
highest seen) has restarted its numbering: it starts afresh instead of being refused forever.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from enum import Enum


class SeqVerdict(Enum):
    NEW = "new"  # above everything seen (or the first)
    FILLED = "filled"  # a gap closed by a late arrival
    DUPLICATE = "duplicate"
    RESTARTED = "restarted"  # the source's numbering started again


@dataclass
class _Source:
    highest: int
    holes: set[int] = field(default_factory=set)
    missing: int = 0  # holes opened and not filled (includes forgotten ones)


@dataclass
class SeqTracker:
    """The seq bookkeeping of one target's sources; ``missed`` is the net number never received."""

    max_sources: int = 64
    max_holes: int = 4096
    restart_gap: int = 1024
    _sources: OrderedDict[str, _Source] = field(default_factory=OrderedDict)
    missed: int = 0

    def observe(self, source: str, seq: int, *, anonymous: bool = False) -> SeqVerdict:
        """Record ``seq`` of ``source``; ``anonymous`` sources (no zenoh source id) may restart."""
        s = self._sources.get(source)
        if s is None:
            self._sources[source] = _Source(highest=seq)
            while len(self._sources) > self.max_sources:
                self._sources.popitem(last=False)  # its open holes stay counted in ``missed``
            return SeqVerdict.NEW
        self._sources.move_to_end(source)
        if seq > s.highest:
            gap = seq - s.highest - 1
            if gap:
                room = max(0, self.max_holes - len(s.holes))
                s.holes.update(range(seq - min(gap, room), seq))
                s.missing += gap
                self.missed += gap
            s.highest = seq
            return SeqVerdict.NEW
        if seq in s.holes:
            s.holes.discard(seq)
            s.missing -= 1
            self.missed -= 1
            return SeqVerdict.FILLED
        if anonymous and seq < s.highest - self.restart_gap:
            self._sources[source] = _Source(highest=seq)
            return SeqVerdict.RESTARTED
        return SeqVerdict.DUPLICATE

    def sources(self) -> list[str]:
        """The sources known, least recently seen first."""
        return list(self._sources)

    def export(self, source: str) -> tuple[int, list[int]] | None:
        """``(highest, sorted holes)`` of ``source`` (a checkpoint of what was seen), None if unknown."""
        s = self._sources.get(source)
        return None if s is None else (s.highest, sorted(s.holes))

    def restore(self, source: str, highest: int, holes: list[int]) -> None:
        """Seen: every seq up to ``highest`` except ``holes`` (not counted missed: a checkpoint's view)."""
        self._sources[source] = _Source(highest=int(highest), holes={int(h) for h in holes})

    def __len__(self) -> int:
        return len(self._sources)
