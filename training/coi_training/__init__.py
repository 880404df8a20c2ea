"""coi's training package: readers of the play dataset written by `coi collect` / `coi drift`."""

from .data import DatasetError, PlayData, VARIANTS

__all__ = ["DatasetError", "PlayData", "VARIANTS"]
