"""The steps missing from a bag's per-step topics, found by their stamps.

A lockstep run numbers its steps by their stamps: step k of every per-step topic (/clock, the
state, the command) is stamped k * period, from step 0 to the run's last. So whatever lost
them (a chunk repair-bag dropped, a salvaging read, a recorder of another kind that dropped
messages, a run that stopped early), the missing steps are found from the stamps alone: each
range of consecutive missing steps is a Gap, with its count and times. A bag whose
configuration says the loop ran free (the plant stepping on its own timer) is not numbered
by its controller's answers: a step without a command of its stamp is a *held* period (the
plant held the last command), reported apart; its missing states are still gaps.

The stamps are read from the CDR bytes (a Clock, or a Header first), without decoding; the
period and the expected number of steps come from the bag's configuration (the runner's
latched /experiment/configuration, or metadata.yaml's custom_data), else from the stamps
(the commonest difference; the last stamp ends the record).
"""
import json
import struct
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from experiment_runner.bag.reader import CONFIGURATION_TOPIC, iter_raw_messages, open_bag
from experiment_runner.bag.records import Damage
from platform_sim import contract

PER_STEP_TOPICS = (contract.CLOCK_TOPIC, contract.STATE_TOPIC, contract.COMMAND_TOPIC)


def cdr_stamp_ns(cdr: bytes) -> int:
    """The stamp a Clock or a Header-first message starts with (sec int32, nanosec uint32)."""
    sec, nanosec = struct.unpack_from("<iI" if cdr[1] == 1 else ">iI", cdr, 4)
    return sec * 1_000_000_000 + nanosec


@dataclass(frozen=True)
class Gap:
    """Consecutive steps first_step..last_step (inclusive) missing on one topic."""

    topic: str
    first_step: int
    last_step: int
    period_ns: int

    @property
    def count(self) -> int:
        return self.last_step - self.first_step + 1

    @property
    def start_s(self) -> float:
        return self.first_step * self.period_ns / 1e9

    @property
    def end_s(self) -> float:
        return self.last_step * self.period_ns / 1e9

    def as_dict(self) -> dict:
        return {"topic": self.topic, "first_step": self.first_step,
                "last_step": self.last_step, "count": self.count,
                "start_s": round(self.start_s, 9), "end_s": round(self.end_s, 9)}

    def __str__(self) -> str:
        steps = "step" if self.count == 1 else "steps"
        return (f"{self.topic}: {self.count} {steps} missing, {self.start_s:.3f}-"
                f"{self.end_s:.3f} s (steps {self.first_step}-{self.last_step})")


def stamp_steps(stamps_ns: Iterable[int], period_ns: int) -> np.ndarray:
    """The distinct step numbers of stamps (a stamp off the period's grid counts for its
    nearest step; repeats count once), sorted."""
    return np.unique(np.rint(np.asarray(list(stamps_ns), dtype=np.float64)
                             / period_ns).astype(np.int64))


def find_gaps(topic: str, stamps_ns: Iterable[int], period_ns: int,
              expected_steps: int | None = None, first_step: int = 0) -> list[Gap]:
    """The ranges of steps first_step..expected_steps-1 (or up to the last stamp) that no
    stamp has."""
    steps = stamp_steps(stamps_ns, period_ns)
    steps = steps[steps >= first_step]
    end = expected_steps if expected_steps is not None else (
        int(steps[-1]) + 1 if steps.size else first_step)
    steps = steps[steps < end]
    # the present steps with sentinels on both sides: a gap lies between two neighbours
    bounds = np.concatenate(([first_step - 1], steps, [end]))
    holes = np.nonzero(np.diff(bounds) > 1)[0]
    return [Gap(topic, int(bounds[i]) + 1, int(bounds[i + 1]) - 1, period_ns) for i in holes]


def steps_in(gaps: Sequence[Gap], start_s: float, end_s: float) -> int:
    """How many of the gaps' steps lie in [start_s, end_s]."""
    total = 0
    for gap in gaps:
        first = max(gap.start_s, start_s)
        last = min(gap.end_s, end_s)
        if last >= first:
            period_s = gap.period_ns / 1e9
            total += int(round((last - first) / period_s)) + 1
    return total


@dataclass(frozen=True)
class StepReport:
    """What a bag's per-step topics lack: gaps (lockstep) and held periods (free-running)."""

    mode: str  # "lockstep" or "free-running"
    period_ns: int
    expected_steps: int | None  # None: no configuration; the record's last stamp ends it
    present: Mapping[str, int] = field(default_factory=dict)  # distinct steps per topic
    gaps: tuple[Gap, ...] = ()
    held: tuple[Gap, ...] = ()  # free-running: steps without a command of their stamp

    @property
    def missing(self) -> int:
        """Steps missing on the state topic (what the metrics are computed on)."""
        return sum(g.count for g in self.gaps if g.topic == contract.STATE_TOPIC)

    def lines(self) -> list[str]:
        """One line per gap (and a total), empty when nothing is missing."""
        out = [f"{gap}" for gap in self.gaps]
        if self.held:
            held = sum(g.count for g in self.held)
            out.append(f"{contract.COMMAND_TOPIC}: {held} held periods (free-running: the plant "
                       f"held its last command) in {len(self.held)} ranges, first "
                       f"{self.held[0].start_s:.3f}-{self.held[0].end_s:.3f} s")
        return out

    def as_dict(self) -> dict:
        return {"mode": self.mode, "period_s": self.period_ns / 1e9,
                "expected_steps": self.expected_steps, "present": dict(self.present),
                "missing_steps": {t: sum(g.count for g in self.gaps if g.topic == t)
                                  for t in self.present},
                "gaps": [g.as_dict() for g in self.gaps],
                "held_periods": sum(g.count for g in self.held),
                "held": [g.as_dict() for g in self.held]}


def _loop_settings(configuration: Mapping) -> tuple[int | None, bool | None, int | None]:
    """(period ns, lockstep, steps) from a runner configuration, None where it has none."""
    plant = (configuration.get("experiment") or {}).get("plant") or {}
    period = plant.get("loop.period_s")
    lockstep = plant.get("loop.lockstep")
    steps = plant.get("loop.max_steps")
    return (round(float(period) * 1e9) if period else None,
            None if lockstep is None else bool(lockstep),
            int(steps) if steps else None)


def _commonest_difference(stamps: Sequence[int]) -> int | None:
    diffs = np.diff(np.unique(np.asarray(stamps, dtype=np.int64)))
    if not diffs.size:
        return None
    values, counts = np.unique(diffs, return_counts=True)
    return int(values[np.argmax(counts)])


def step_report(folder, *, salvage: bool = False, damage: list[Damage] | None = None,
                configuration: Mapping | None = None) -> StepReport | None:
    """The gaps of a bag's per-step topics; None if it has none of them (or too few stamps
    to tell a period). ``salvage`` and ``damage`` as for iter_messages."""
    bag = open_bag(folder)
    stamps: dict[str, list[int]] = {}
    found_configuration = None
    for _, topic, cdr in iter_raw_messages(bag, [*PER_STEP_TOPICS, CONFIGURATION_TOPIC],
                                           salvage=salvage, damage=damage):
        if topic == CONFIGURATION_TOPIC:
            found_configuration = cdr
            continue
        stamps.setdefault(topic, []).append(cdr_stamp_ns(cdr))
    if configuration is None:
        configuration = _configuration(bag, found_configuration)
    period_ns, lockstep, expected = _loop_settings(configuration)
    if period_ns is None:
        period_ns = _commonest_difference(stamps.get(contract.STATE_TOPIC)
                                          or next(iter(stamps.values()), []))
    if period_ns is None or not stamps:
        return None
    free_running = lockstep is False
    configured = expected is not None
    first = 0  # the runner's steps start at 0; another recorder's at its first stamp
    if not configured:
        ends = [stamp_steps(s, period_ns) for s in stamps.values()]
        first = min(int(e[0]) for e in ends)
        expected = max(int(e[-1]) for e in ends) + 1
    gaps: list[Gap] = []
    held: list[Gap] = []
    present = {}
    for topic in PER_STEP_TOPICS:
        if topic not in stamps:
            continue
        found = find_gaps(topic, stamps[topic], period_ns, expected, first)
        present[topic] = expected - first - sum(g.count for g in found)
        if free_running and topic == contract.COMMAND_TOPIC:
            held.extend(found)
        else:
            gaps.extend(found)
    return StepReport("free-running" if free_running else "lockstep", period_ns,
                      expected if configured else None, present, tuple(gaps), tuple(held))


def _configuration(bag, latched: bytes | None) -> dict:
    if latched is not None:
        try:  # std_msgs/String: CDR header, uint32 length, the text and its NUL
            length = struct.unpack_from("<I" if latched[1] == 1 else ">I", latched, 4)[0]
            return json.loads(latched[8:8 + length - 1].decode())
        except (ValueError, UnicodeDecodeError, struct.error):
            pass
    custom = (bag.metadata or {}).get("custom_data") or {}
    try:
        return json.loads(custom["configuration"]) if "configuration" in custom else {}
    except ValueError:
        return {}


def describe(report: StepReport | None, folder: Path | str) -> str:
    """One line for a tool's output: the bag's missing steps, or that it has none."""
    if report is None:
        return f"{folder}: no per-step topics"
    total = sum(g.count for g in report.gaps)
    if not total and not report.held:
        return f"{folder}: no step missing ({report.mode}, steps by their stamps)"
    return f"{folder}: " + "; ".join(report.lines())
