"""The node's counters and its last refusal, in one record: every refused command, poke or client message
goes through Stats.reject, so /diagnostics' last_rejection names whatever was refused last. No rclpy."""
from __future__ import annotations

import time

WARN_PERIOD = 2.0  # s wall between two warnings of one kind


class Stats:
    """Counts what the node took and refused; warns through `warn_line` at most every WARN_PERIOD per kind."""

    def __init__(self, warn_line, clock=time.monotonic):
        self.warn_line = warn_line  # e.g. the node logger's warning
        self.clock = clock
        self.accepted = 0
        self.rejected = 0  # commands and pokes refused
        self.clamped = 0
        self.pokes = 0
        self.foxglove_rejected = 0  # client messages refused before the command path (size, channel, bytes)
        self.schedule_drops = 0  # times the simulation fell behind its schedule and its backlog was dropped
        self.last_rejection: tuple[float, str] | None = None  # (monotonic time, "topic field: why")
        self._last_warn: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def warn(self, kind: str, text: str) -> None:
        """A warning at most every WARN_PERIOD s per kind (topic and field), with the count held back."""
        now = self.clock()
        last = self._last_warn.get(kind)
        if last is not None and now - last < WARN_PERIOD:
            self._suppressed[kind] = self._suppressed.get(kind, 0) + 1
            return
        held = self._suppressed.pop(kind, 0)
        self._last_warn[kind] = now
        self.warn_line(text + (f" (and {held} more like it)" if held else ""))

    def reject(self, text: str, kind: str, foxglove: bool = False) -> None:
        """Count a refusal (a command or poke; with foxglove, a client message refused before them), keep it as
        the last rejection and warn about it."""
        if foxglove:
            self.foxglove_rejected += 1
        else:
            self.rejected += 1
        self.last_rejection = (self.clock(), text)
        self.warn(kind, f"rejected: {text}")

    def accept(self, clamped: bool = False, poke: bool = False) -> None:
        self.accepted += 1
        self.clamped += bool(clamped)
        self.pokes += bool(poke)

    def rejection_values(self) -> dict:
        """last_rejection and since_rejection, as messages.diagnostics takes them ({} before the first)."""
        if self.last_rejection is None:
            return {}
        at, text = self.last_rejection
        return dict(last_rejection=text, since_rejection=self.clock() - at)
