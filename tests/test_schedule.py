import math

import pytest

from warpflow.schedule import (
    Any,
    AtEnd,
    AtTimes,
    Callback,
    EveryInterval,
    EveryNSteps,
    next_output_time,
    time_tolerance,
)


def run_loop(schedules, end_time, dt_max):
    """A loop like Simulation's: dt shortened to land on the next output time."""
    fired = {i: [] for i in range(len(schedules))}
    t, step = 0.0, 0
    for i, s in enumerate(schedules):  # outputs of the initial state
        if s.due(step, t):
            fired[i].append((step, t))
    while t < end_time - time_tolerance(end_time):
        target = min(s.next_time(t) for s in schedules)
        dt = min(dt_max, target - t, end_time - t)
        assert dt > 0
        t += dt
        step += 1
        for i, s in enumerate(schedules):
            if s.due(step, t):
                fired[i].append((step, t))
    return fired, step, t


def assert_times_equal(got, expected):
    assert len(got) == len(expected)
    for g, e in zip(got, expected):
        assert abs(g - e) <= 1e-12 * max(1.0, abs(e)), (g, e)


def test_at_times_and_interval_land_exactly_with_overshooting_dt():
    times = [0.05, 0.33, 0.7, 1.0, 1.2345]
    at = AtTimes([0.7, 0.05, 1.2345, 0.33, 1.0, 0.33])  # unsorted, duplicated
    every = EveryInterval(0.25, start=0.1)
    fired, _, _ = run_loop([at, every], end_time=1.3, dt_max=0.11)
    assert_times_equal([t for _, t in fired[0]], times)
    assert_times_equal([t for _, t in fired[1]], [0.1 + k * 0.25 for k in range(5)])
    assert at.times == tuple(times)


def test_every_n_steps():
    s = EveryNSteps(3)
    assert s.next_time(0.0) == math.inf
    assert [k for k in range(1, 13) if s.due(k, 0.1 * k)] == [3, 6, 9, 12]
    assert s.due(0, 0.0)  # the initial state counts


def test_any_fires_on_each_member_and_advances_all():
    interval = EveryInterval(0.5)
    steps = EveryNSteps(4)
    both = Any(interval, steps)
    fired, _, _ = run_loop([both], end_time=2.0, dt_max=0.15)
    fire_steps = [step for step, _ in fired[0]]
    fire_times = [t for _, t in fired[0]]
    # interval targets 0.5, 1.0, 1.5, 2.0 reached exactly, plus every 4th step
    for target in (0.5, 1.0, 1.5, 2.0):
        assert any(abs(t - target) < 1e-12 for t in fire_times)
    assert fire_steps[0] == 0 and fire_times[0] == 0.0
    assert all(s in fire_steps for s in range(0, max(fire_steps) + 1, 4))
    assert len(fire_steps) == len(set(fire_steps))
    assert both.next_time(0.6) == pytest.approx(1.0, abs=0)


def test_interval_no_drift_after_1e5_intervals():
    s = EveryInterval(0.1)
    n = 100_000
    fired, _, t_end = run_loop([s], end_time=n * 0.1, dt_max=0.07)
    times = [t for _, t in fired[0]]
    assert len(times) == n + 1  # k = 0..n
    assert times[0] == 0.0
    worst = max(abs(t - k * 0.1) / (k * 0.1) for k, t in enumerate(times[1:], start=1))
    assert worst <= 1e-12
    # Accumulating 0.1 would drift by ~1e-9 relative after 1e6 additions; targets do not.
    for k in (10, 12_345, 999_999):
        assert s.next_time(k * 0.1) == (k + 1) * 0.1
    assert s.next_time(1_000_000 * 0.1 * (1 - 1e-8)) == 1_000_000 * 0.1
    assert s.next_time(1_000_000 * 0.1 * (1 - 1e-10)) == 1_000_001 * 0.1  # within tolerance


def test_tolerance_counts_a_target_reached():
    s = AtTimes([1.0, 2.0])
    assert not s.due(1, 1.0 - 1e-8)
    assert s.due(2, 1.0 - 1e-10)  # rounding of t + dt
    assert s.next_time(1.0 - 1e-10) == 2.0
    assert not s.due(3, 1.5)
    assert s.due(4, 2.0)
    assert not s.due(5, 3.0)  # each time fires exactly once
    assert s.next_time(3.0) == math.inf
    s.reset()
    assert s.due(1, 5.0)  # all passed targets collapse into one firing
    assert not s.due(2, 6.0)


def test_reset_to_restart_time_skips_written_outputs():
    s = EveryInterval(1.0)
    s.reset(3.0)
    assert not s.due(0, 3.0)
    assert s.next_time(3.0) == 4.0
    assert s.due(1, 4.0)
    a = AtTimes([1, 2, 5])
    a.reset(2.0)
    assert not a.due(10, 2.5)
    assert a.due(11, 5.0)


def test_at_end_fires_once_and_not_twice_for_the_same_step():
    end = AtEnd()
    assert end.next_time(0.0) == math.inf
    assert not end.due(5, 1.0)
    assert end.final(5, 1.0)
    assert not end.final(5, 1.0)

    combined = Any(AtTimes([1.0]), AtEnd())
    assert combined.due(7, 1.0)
    assert not combined.final(7, 1.0)  # the final state was just written
    combined.reset()
    assert combined.final(3, 0.5)
    assert not EveryNSteps(2).final(4, 1.0)


def test_callback_and_next_output_time():
    calls = []

    def write_snapshot(sim):
        calls.append(sim)

    cb = Callback(write_snapshot, AtTimes([2.0, 4.0]))
    assert cb.name == "write_snapshot"
    cbs = [cb, Callback(print, EveryInterval(1.5), "print"), Callback(print, EveryNSteps(10))]
    assert next_output_time(cbs, 0.0) == 1.5
    assert next_output_time(cbs, 1.5) == 2.0
    assert next_output_time(cbs, 4.5) == 6.0
    assert next_output_time([], 0.0) == math.inf
    with pytest.raises(ValueError, match="schedule must be a Schedule"):
        Callback(print, 3)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: EveryNSteps(0), r"EveryNSteps: n must be an integer >= 1, got 0"),
        (lambda: EveryNSteps(2.5), r"n must be an integer >= 1, got 2\.5"),
        (lambda: EveryInterval(0.0), r"EveryInterval: interval must be a finite number > 0"),
        (lambda: EveryInterval(-1), r"interval must be a finite number > 0 \(seconds\), got -1"),
        (lambda: EveryInterval(math.inf), r"interval must be a finite number > 0"),
        (lambda: EveryInterval(1.0, start=-2), r"start must be a finite number >= 0, got -2"),
        (lambda: AtTimes([1.0, math.nan]), r"AtTimes: times must be a finite number >= 0, got nan"),
        (lambda: AtTimes([-0.5]), r"times must be a finite number >= 0, got -0\.5"),
        (lambda: AtTimes([math.inf]), r"times must be a finite number >= 0, got inf"),
        (lambda: Any(), r"Any: schedules must hold at least one Schedule"),
    ],
)
def test_invalid_arguments(make, message):
    with pytest.raises(ValueError, match=message):
        make()
