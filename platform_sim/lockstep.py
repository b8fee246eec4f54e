"""The plant's side of the lockstep protocol, without ROS.

Step k means: the plant has published its state at t_k = k T and awaits the command stamped t_k.
When it arrives the plant advances to t_{k+1}. Until the controller has answered step 0, step 0
is re-sent: messages published before a subscriber matched are lost, and this makes start-up
independent of the order in which processes come up. Receivers drop repeats by stamp.
"""
from collections import Counter
from dataclasses import dataclass, field


@dataclass
class LockstepProtocol:
    period_ns: int
    max_steps: int = 0  # 0: unbounded
    step: int = 0  # the step whose command is awaited (or whose state awaits publishing)
    published_step: int = -1
    finished: bool = False
    counts: Counter = field(default_factory=Counter)

    @property
    def stamp_ns(self) -> int:
        return self.step * self.period_ns

    @property
    def in_handshake(self) -> bool:
        """True while step 0 must still be re-sent: until the plant has its command."""
        return self.step == 0

    @property
    def awaiting_command(self) -> bool:
        return not self.finished and self.published_step == self.step

    def may_publish(self) -> bool:
        """Whether the current step's state is still to go out."""
        return not self.finished and self.published_step != self.step

    def resend_current(self) -> None:
        """Allow the current step's state out again (after an alarm swallowed its answer)."""
        self.published_step = -1

    def mark_published(self) -> None:
        self.published_step = self.step

    def classify_command(self, stamp_ns: int) -> str:
        """'current', or why a command with this stamp must not be applied."""
        if stamp_ns % self.period_ns:
            return "unaligned_stamp"
        k = stamp_ns // self.period_ns
        if k < self.step or (k == self.step and not self.awaiting_command):
            return "duplicate_stamp"
        if k > self.step:
            return "future_stamp"
        return "current"

    def advanced(self) -> None:
        self.step += 1
        if self.max_steps and self.step >= self.max_steps:
            self.finished = True
