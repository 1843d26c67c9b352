"""Schedules that decide when a callback of the simulation loop fires.

The loop does no I/O. Output writers, progress bars, NaN checks and stop rules are
:class:`Callback` objects: a function ``func(sim)`` and a :class:`Schedule`. The loop uses
schedules in three ways::

    for cb in callbacks:                        # optional: outputs of the initial state
        if cb.schedule.due(sim.step, sim.time):
            cb.func(sim)
    while sim.time < end_time:
        dt = min(dt_cfl, next_output_time(callbacks, sim.time) - sim.time, end_time - sim.time)
        sim.advance(dt)                         # lands exactly on the next output time
        for cb in callbacks:
            if cb.schedule.due(sim.step, sim.time):
                cb.func(sim)
    for cb in callbacks:                        # once, after the last step
        if cb.schedule.final(sim.step, sim.time):
            cb.func(sim)

Time-based schedules (:class:`EveryInterval`, :class:`AtTimes`) report their next target
through :meth:`Schedule.next_time`, so the loop can shorten dt to land on it. A target counts
as reached when ``t >= target - time_tolerance(target)`` with
``time_tolerance(t) = 1e-9 * max(1, |t|)``, which absorbs the rounding of ``t + dt``.
Targets are always computed as ``start + k * interval`` (never accumulated), so they do not
drift however long the run.

A schedule fires at most once per ``due`` call even if several targets were passed in one
step (a loop that does not shorten dt); the skipped targets are not replayed.

Run end: :class:`AtEnd` (alone or inside :class:`Any`) fires through
:meth:`Schedule.final`, which the loop calls once after the run stops, whatever the reason
(end time reached, stop rule). ``final`` returns False when the schedule already fired
through ``due`` at that same step, so the final state is not written twice.
"""

from __future__ import annotations

import math
import numbers
from abc import ABC, abstractmethod
from bisect import bisect_left
from dataclasses import dataclass
from typing import Any as _AnyType
from typing import Callable, Iterable

__all__ = [
    "TIME_RTOL",
    "time_tolerance",
    "Schedule",
    "EveryNSteps",
    "EveryInterval",
    "AtTimes",
    "AtEnd",
    "Any",
    "Callback",
    "next_output_time",
]

TIME_RTOL = 1e-9


def time_tolerance(t: float) -> float:
    """Tolerance of time comparisons near ``t``: ``1e-9 * max(1, |t|)`` seconds."""
    return TIME_RTOL * max(1.0, abs(t))


def _reached(t: float, target: float) -> bool:
    # The one comparison used by both due() and next_time(), so they never disagree.
    return t >= target - time_tolerance(target)


def _check_time(value, name: str, owner: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{owner}: {name} must be a finite number >= 0, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value < 0.0:
        raise ValueError(f"{owner}: {name} must be a finite number >= 0, got {value!r}")
    return value


class Schedule(ABC):
    """When a callback fires. Subclasses implement ``_is_due`` (and ``next_time`` if timed)."""

    def __init__(self) -> None:
        self._last_fired_step: int | None = None

    def next_time(self, t: float) -> float:
        """Next simulated time after ``t`` at which this schedule must fire exactly.

        ``math.inf`` for schedules that do not need dt to be shortened.
        """
        return math.inf

    def due(self, step: int, t: float) -> bool:
        """Called after every step with the new step count and time; True: fire now."""
        fired = self._is_due(step, t)
        if fired:
            self._last_fired_step = step
        return fired

    def final(self, step: int, t: float) -> bool:
        """Called once after the run ended at (step, t); True: fire now.

        True only for schedules that fire at the end (:class:`AtEnd`, or :class:`Any`
        holding one) and that did not already fire through :meth:`due` at this step.
        """
        return False

    def reset(self, t: float | None = None) -> None:
        """Forget what has fired. With ``t`` (a restart time), time targets at or before
        ``t`` count as already fired."""
        self._last_fired_step = None

    @abstractmethod
    def _is_due(self, step: int, t: float) -> bool: ...


class EveryNSteps(Schedule):
    """Fires when the step count is a multiple of ``n`` (including step 0)."""

    def __init__(self, n: int) -> None:
        super().__init__()
        if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 1:
            raise ValueError(f"EveryNSteps: n must be an integer >= 1, got {n!r}")
        self.n = int(n)

    def _is_due(self, step: int, t: float) -> bool:
        return step % self.n == 0

    def __repr__(self) -> str:
        return f"EveryNSteps({self.n})"


class EveryInterval(Schedule):
    """Fires at simulated times ``start + k * interval``, k = 0, 1, 2, ..."""

    def __init__(self, interval: float, start: float = 0.0) -> None:
        super().__init__()
        if isinstance(interval, bool) or not isinstance(interval, numbers.Real) or not (
            math.isfinite(float(interval)) and float(interval) > 0.0
        ):
            raise ValueError(
                f"EveryInterval: interval must be a finite number > 0 (seconds), got {interval!r}"
            )
        self.interval = float(interval)
        self.start = _check_time(start, "start", "EveryInterval")
        self._next_k = 0

    def _target(self, k: int) -> float:
        return self.start + k * self.interval

    def _first_unreached_k(self, t: float) -> int:
        """Smallest k whose target is not yet reached at time t."""
        if not _reached(t, self.start):
            return 0
        k = max(0, math.ceil((t - self.start) / self.interval))
        # Correct the floating-point estimate by at most a step or two either way.
        while _reached(t, self._target(k)):
            k += 1
        while k > 0 and not _reached(t, self._target(k - 1)):
            k -= 1
        return k

    def next_time(self, t: float) -> float:
        return self._target(self._first_unreached_k(t))

    def _is_due(self, step: int, t: float) -> bool:
        if not _reached(t, self._target(self._next_k)):
            return False
        self._next_k = self._first_unreached_k(t)
        return True

    def reset(self, t: float | None = None) -> None:
        super().reset(t)
        self._next_k = 0 if t is None else self._first_unreached_k(float(t))

    def __repr__(self) -> str:
        return f"EveryInterval({self.interval!r}, start={self.start!r})"


class AtTimes(Schedule):
    """Fires once at each of the given simulated times (sorted and deduplicated)."""

    def __init__(self, times: Iterable[float]) -> None:
        super().__init__()
        if isinstance(times, numbers.Real):
            times = [times]
        checked = sorted(_check_time(v, "times", "AtTimes") for v in times)
        merged: list[float] = []
        for v in checked:  # times closer than the tolerance are the same output
            if not merged or not _reached(merged[-1], v):
                merged.append(v)
        self.times: tuple[float, ...] = tuple(merged)
        self._next_index = 0

    def _first_unreached_index(self, t: float) -> int:
        i = bisect_left(self.times, t)  # times[i-1] < t <= times[i]
        while i < len(self.times) and _reached(t, self.times[i]):
            i += 1
        while i > 0 and not _reached(t, self.times[i - 1]):
            i -= 1
        return i

    def next_time(self, t: float) -> float:
        i = self._first_unreached_index(t)
        return self.times[i] if i < len(self.times) else math.inf

    def _is_due(self, step: int, t: float) -> bool:
        i = self._next_index
        if i >= len(self.times) or not _reached(t, self.times[i]):
            return False
        self._next_index = self._first_unreached_index(t)
        return True

    def reset(self, t: float | None = None) -> None:
        super().reset(t)
        self._next_index = 0 if t is None else self._first_unreached_index(float(t))

    def __repr__(self) -> str:
        return f"AtTimes({list(self.times)!r})"


class AtEnd(Schedule):
    """Fires once, through :meth:`Schedule.final`, when the run has ended."""

    def __init__(self) -> None:
        super().__init__()
        self._fired_at_end = False

    def _is_due(self, step: int, t: float) -> bool:
        return False

    def final(self, step: int, t: float) -> bool:
        if self._fired_at_end or self._last_fired_step == step:
            return False
        self._fired_at_end = True
        return True

    def reset(self, t: float | None = None) -> None:
        super().reset(t)
        self._fired_at_end = False

    def __repr__(self) -> str:
        return "AtEnd()"


class Any(Schedule):
    """Fires when any of its schedules fires (all of them are told about every step)."""

    def __init__(self, *schedules: Schedule) -> None:
        super().__init__()
        if not schedules:
            raise ValueError("Any: schedules must hold at least one Schedule, got none")
        for s in schedules:
            if not isinstance(s, Schedule):
                raise ValueError(f"Any: every argument must be a Schedule, got {s!r}")
        self.schedules: tuple[Schedule, ...] = schedules

    def next_time(self, t: float) -> float:
        return min(s.next_time(t) for s in self.schedules)

    def _is_due(self, step: int, t: float) -> bool:
        # No short-circuit: every child must see the step to advance its own targets.
        results = [s.due(step, t) for s in self.schedules]
        return any(results)

    def final(self, step: int, t: float) -> bool:
        results = [s.final(step, t) for s in self.schedules]
        return any(results) and self._last_fired_step != step

    def reset(self, t: float | None = None) -> None:
        super().reset(t)
        for s in self.schedules:
            s.reset(t)

    def __repr__(self) -> str:
        return "Any(" + ", ".join(repr(s) for s in self.schedules) + ")"


@dataclass
class Callback:
    """A function ``func(sim)`` that the loop calls whenever ``schedule`` fires."""

    func: Callable[[_AnyType], _AnyType]
    schedule: Schedule
    name: str = ""

    def __post_init__(self) -> None:
        if not callable(self.func):
            raise ValueError(f"Callback: func must be callable, got {self.func!r}")
        if not isinstance(self.schedule, Schedule):
            raise ValueError(f"Callback: schedule must be a Schedule, got {self.schedule!r}")
        if not self.name:
            self.name = getattr(self.func, "__name__", type(self.func).__name__)


def next_output_time(callbacks: Iterable[Callback | Schedule], t: float) -> float:
    """Earliest time after ``t`` at which any callback must fire exactly (inf if none)."""
    result = math.inf
    for cb in callbacks:
        schedule = cb if isinstance(cb, Schedule) else cb.schedule
        result = min(result, schedule.next_time(t))
    return result
