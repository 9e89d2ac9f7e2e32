"""What every design model shares: its state count from its state names."""

from __future__ import annotations

__all__ = ["NamedStates"]


class NamedStates:
    """A design model's ``nx`` is the length of its ``state_names``: one source for both (the
    syntheses size their LMIs by ``nx``; the observers name their estimates by the names)."""

    state_names: tuple[str, ...]

    @property
    def nx(self) -> int:
        return len(self.state_names)
