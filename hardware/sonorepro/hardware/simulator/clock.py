"""The simulated clock every simulated device shares, and the loop clocks that pace a servo loop on it.

Two ways to run: in *simulated time* the world only moves when a loop clock (or a caller) advances it, so a 20 s
scan runs in a fraction of a second and every run is reproducible; in *real time* the world's clock is the
monotonic clock and the physics catches up with the elapsed time whenever somebody looks, so the live UI sees a
robot that moves at the speed of a real one. Both are behind ``sonorepro.hardware.interfaces.LoopClock``.
"""

from __future__ import annotations

import time
from typing import Protocol

NS_PER_S = 1_000_000_000


class Advanceable(Protocol):
    """What a loop clock needs from the world: its time and a way to step it to a later time."""

    def now_ns(self) -> int:
        """The world's current time (ns)."""
        ...

    def advance_to(self, t_ns: int) -> None:
        """Step physics and sensors up to ``t_ns`` (ns); a time in the past does nothing."""
        ...


def seconds_to_ns(t_s: float) -> int:
    """Seconds (float) to integer nanoseconds, rounded to the nearest nanosecond."""
    return round(t_s * NS_PER_S)


def _check_period(period_s: float) -> int:
    if not period_s > 0.0:
        raise ValueError(f"loop period must be positive seconds, got {period_s!r}")
    return seconds_to_ns(period_s)


class SimLoopClock:
    """Paces a loop in simulated time: each ``wait_tick`` advances the shared world by what is left of the period.

    Parameters
    ----------
    world : Advanceable
        The world whose clock and physics this loop drives.
    period_s : float
        Loop period in seconds (0.002 for the 500 Hz control loop).
    """

    def __init__(self, world: Advanceable, period_s: float) -> None:
        self._period_ns = _check_period(period_s)
        self.period_s = period_s
        self._world = world
        self.overruns = 0

    def start_tick(self) -> int:
        """Mark the start of a tick; returns the simulated time (ns)."""
        return self._world.now_ns()

    def wait_tick(self, tick_start_ns: int) -> None:
        """Advance the world to one period after ``tick_start_ns`` (counted as an overrun if already past it)."""
        deadline = tick_start_ns + self._period_ns
        if self._world.now_ns() > deadline:
            self.overruns += 1
            return
        self._world.advance_to(deadline)

    def now_ns(self) -> int:
        """The simulated time (ns)."""
        return self._world.now_ns()


SPIN_NS = 300_000  # the last 0.3 ms of a real-time tick is spun, not slept


class RealTimeLoopClock:
    """Paces a loop on the monotonic clock (like ``initPeriod``/``waitPeriod``) and lets the world catch up.

    The world's clock in real-time mode is ``time.monotonic_ns()``, so tick stamps and sample stamps are on one
    clock. A tick that ran longer than its period is counted in ``overruns`` and not slept for.
    """

    def __init__(self, world: Advanceable, period_s: float) -> None:
        self._period_ns = _check_period(period_s)
        self.period_s = period_s
        self._world = world
        self.overruns = 0

    def start_tick(self) -> int:
        """Mark the start of a tick; returns ``time.monotonic_ns()``."""
        return time.monotonic_ns()

    def wait_tick(self, tick_start_ns: int) -> None:
        """Step the world up to now, then wait until one period after ``tick_start_ns``.

        The physics runs before the wait so it does not delay the next tick, and the wait sleeps coarsely then
        spins the last ``SPIN_NS``: ``time.sleep`` alone overshoots by 50-200 us, which is the jitter budget.
        """
        deadline_ns = tick_start_ns + self._period_ns
        self._world.advance_to(min(time.monotonic_ns(), deadline_ns))
        remaining_ns = deadline_ns - time.monotonic_ns()
        if remaining_ns <= 0:
            self.overruns += 1
            return
        if remaining_ns > SPIN_NS:
            time.sleep((remaining_ns - SPIN_NS) / NS_PER_S)
        while time.monotonic_ns() < deadline_ns:
            pass

    def now_ns(self) -> int:
        """The monotonic clock (ns)."""
        return time.monotonic_ns()
