"""Exceptions the runtime's coroutines use to end an episode (not the run)."""

from __future__ import annotations


class EpisodeStop(Exception):
    """Ends the episode (not the run) with `reason`."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail
