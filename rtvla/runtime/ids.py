"""Ids unique over a run (not per episode), so provenance like {"chunk": 12} is unambiguous."""

from __future__ import annotations


class RunIds:
    def __init__(self) -> None:
        self._next: dict[str, int] = {}

    def next(self, kind: str) -> int:
        value = self._next.get(kind, 0)
        self._next[kind] = value + 1
        return value
