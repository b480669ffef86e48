"""Where a view goes (``--viewer``), apart from the package so the viewers import it, not each other."""

from __future__ import annotations

from dataclasses import dataclass

from bridge.errors import SettingsError

KINDS = ("off", "spawn", "connect", "save")


@dataclass(frozen=True)
class ViewerSpec:
    """Where the view goes: ``kind`` in ``KINDS``; ``target`` the address (connect) or file (save)."""

    kind: str = "off"
    target: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise SettingsError(
                f"--viewer must be one of spawn, connect ADDR, save FILE.rrd, got {self.kind!r}"
            )
        if self.kind in ("connect", "save") and not self.target:
            raise SettingsError(
                f"--viewer {self.kind} needs an argument ({'ADDR' if self.kind == 'connect' else 'FILE.rrd'})"
            )
        if self.kind in ("off", "spawn") and self.target:
            raise SettingsError(f"--viewer {self.kind} takes no argument, got {self.target!r}")
        if self.kind != "off":  # every mode logs through rerun's SDK, connect and save too
            from mua_config.extras import require_extra

            require_extra("viewer", f"--viewer {self.kind}")

    @staticmethod
    def parse(tokens: list[str] | None) -> ViewerSpec:
        """From the ``--viewer`` tokens (None: off)."""
        if not tokens:
            return ViewerSpec()
        if len(tokens) > 2:
            raise SettingsError(f"--viewer takes at most two words, got {tokens!r}")
        return ViewerSpec(tokens[0], tokens[1] if len(tokens) == 2 else "")

    def as_args(self) -> list[str]:
        """The command-line words that give this spec (for child processes)."""
        return [] if self.kind == "off" else ["--viewer", self.kind, *([self.target] if self.target else [])]
