"""The warning a node raises on /diagnostics for rejected input, as a latched condition (no rclpy).

The first rejection after good input raises it (WARN, with the count of rejections and the
last reason in the message); it clears, back to OK, once the node's input has been good for
CLEARS_AFTER_S of wall-clock time: good input (an applied command, an answered state) arrived at
least that long after the last rejection. The node logs both moments; the counts by reason stay
on /diagnostics, and the OK message keeps the total, so the history is not lost.
"""
CLEARS_AFTER_S = 1.0


class RejectionWarning:
    """``what``: what is rejected, plural ("commands", "inputs")."""

    def __init__(self, what: str) -> None:
        self.what = what
        self.total = 0
        self.last = ""  # "reason: detail" of the last rejection
        self.active = False
        self._rejected_at = 0.0  # wall time (time.monotonic) of the last rejection
        self._good_at_rejection = 0  # the count of good inputs then

    def reject(self, reason: str, good_count: int, now: float) -> bool:
        """Count one rejection; whether it raised the warning (it was clear)."""
        self.total += 1
        self.last = reason
        self._rejected_at, self._good_at_rejection = now, good_count
        raised, self.active = not self.active, True
        return raised

    def settle(self, good_count: int, last_good_s: float) -> bool:
        """Whether the warning clears now: good input ``good_count`` has grown since the last
        rejection and the latest came CLEARS_AFTER_S or more after it (``last_good_s``, on the
        same clock as ``reject``'s ``now``)."""
        if (self.active and good_count > self._good_at_rejection
                and last_good_s - self._rejected_at >= CLEARS_AFTER_S):
            self.active = False
            return True
        return False

    @property
    def warning(self) -> str:
        """The WARN's message."""
        return f"rejected {self.what} ({self.total}); last: {self.last}"

    @property
    def cleared(self) -> str:
        """What the log says when the warning clears."""
        return (f"{self.what} good again for {CLEARS_AFTER_S:g} s; rejected {self.what} so "
                f"far: {self.total} (last: {self.last}); /diagnostics back to OK")

    def history(self, ok_text: str) -> str:
        """The OK message ``ok_text``, with the total of earlier rejections if there were any."""
        if not self.total:
            return ok_text
        return f"{ok_text}; rejected {self.what} earlier: {self.total} (last: {self.last})"
