"""One-line terminal progress bar for a run, quiet when output is not a terminal."""

from __future__ import annotations

import enum
import math
import sys
import time
from typing import Callable, TextIO

__all__ = ["ProgressMode", "ProgressBar", "format_duration"]


class ProgressMode(str, enum.Enum):
    AUTO = "auto"  # draw only when the stream is a terminal
    ALWAYS = "always"
    NEVER = "never"


def format_duration(seconds: float) -> str:
    """H:MM:SS, or '?:??:??' when unknown."""
    if not math.isfinite(seconds) or seconds < 0:
        return "?:??:??"
    minutes, secs = divmod(int(round(seconds)), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}"


def _is_tty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed file
        return False


class ProgressBar:
    """``[######....] t=0.512/1.413 s  step 1234  812 steps/s  ETA 0:00:02``

    ``update(t, step)`` redraws at most every ``min_interval`` wall seconds; rates and the ETA
    are measured from the first update, so a restarted run reports its own speed.
    ``enabled``: "auto" (only if ``stream.isatty()``), "always" or "never"; when disabled,
    nothing at all is written. ``clock`` is injectable for tests.
    """

    def __init__(
        self,
        end_time: float,
        *,
        stream: TextIO | None = None,
        enabled: str | ProgressMode | bool = "auto",
        min_interval: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
        width: int = 30,
    ) -> None:
        if not end_time > 0:
            raise ValueError(f"ProgressBar: end_time must be > 0 (seconds), got {end_time!r}")
        if not (min_interval >= 0 and math.isfinite(min_interval)):
            raise ValueError(
                f"ProgressBar: min_interval must be a finite number >= 0 (seconds), got {min_interval!r}"
            )
        if isinstance(enabled, bool):
            mode = ProgressMode.ALWAYS if enabled else ProgressMode.NEVER
        else:
            try:
                mode = ProgressMode(enabled)
            except ValueError:
                raise ValueError(
                    f"ProgressBar: enabled must be one of 'auto', 'always', 'never', got {enabled!r}"
                ) from None
        self.stream = sys.stderr if stream is None else stream
        self.end_time = float(end_time)
        self.min_interval = float(min_interval)
        self.width = int(width)
        self._clock = clock
        self.enabled = mode is ProgressMode.ALWAYS or (
            mode is ProgressMode.AUTO and _is_tty(self.stream)
        )
        self._reference: tuple[float, float, int] | None = None  # (wall, t, step) at first update
        self._last_draw: float | None = None
        self._last_state: tuple[float, int] | None = None
        self._drawn_width = 0
        self._closed = False

    def _line(self, t: float, step: int, now: float) -> str:
        fraction = min(max(t / self.end_time, 0.0), 1.0) if math.isfinite(self.end_time) else 0.0
        filled = int(fraction * self.width)
        bar = "#" * filled + "." * (self.width - filled)
        wall0, t0, step0 = self._reference
        elapsed = now - wall0
        if elapsed > 0:
            steps_per_second = f"{(step - step0) / elapsed:.0f}"
            sim_rate = (t - t0) / elapsed
            eta = (self.end_time - t) / sim_rate if sim_rate > 0 else math.inf
            eta = max(eta, 0.0)
        else:
            steps_per_second, eta = "-", math.inf
        return (
            f"[{bar}] t={t:.3f}/{self.end_time:.3f} s  step {step}  "
            f"{steps_per_second} steps/s  ETA {format_duration(eta)}"
        )

    def _draw(self, t: float, step: int, now: float) -> None:
        line = self._line(t, step, now)
        padding = " " * max(0, self._drawn_width - len(line))  # wipe a longer previous line
        self.stream.write("\r" + line + padding)
        self.stream.flush()
        self._drawn_width = len(line)
        self._last_draw = now

    def update(self, t: float, step: int) -> None:
        if not self.enabled or self._closed:
            return
        now = self._clock()
        if self._reference is None:
            self._reference = (now, float(t), int(step))
        self._last_state = (float(t), int(step))
        if self._last_draw is None or now - self._last_draw >= self.min_interval:
            self._draw(float(t), int(step), now)

    def close(self) -> None:
        """Draw the last state and end the line. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        if not self.enabled or self._last_state is None:
            return
        self._draw(*self._last_state, self._clock())
        self.stream.write("\n")
        self.stream.flush()

    def __enter__(self) -> "ProgressBar":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()
