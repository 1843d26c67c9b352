import io

import pytest

from warpflow.progress import ProgressBar, format_duration


class FakeStream(io.StringIO):
    def __init__(self, tty):
        super().__init__()
        self.tty = tty

    def isatty(self):
        return self.tty


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_auto_is_quiet_on_a_non_tty():
    stream = FakeStream(tty=False)
    with ProgressBar(2.0, stream=stream, enabled="auto", clock=FakeClock()) as bar:
        for k in range(10):
            bar.update(0.1 * k, k)
    assert stream.getvalue() == ""


def test_never_is_quiet_even_on_a_tty():
    stream = FakeStream(tty=True)
    bar = ProgressBar(2.0, stream=stream, enabled="never")
    bar.update(1.0, 5)
    bar.close()
    assert stream.getvalue() == ""


def test_auto_draws_on_a_tty():
    stream = FakeStream(tty=True)
    bar = ProgressBar(2.0, stream=stream, clock=FakeClock())
    bar.update(0.0, 0)
    assert stream.getvalue().startswith("\r[")


def test_always_draws_throttled_lines_with_rate_and_eta():
    stream = FakeStream(tty=False)
    clock = FakeClock()
    bar = ProgressBar(10.0, stream=stream, enabled="always", min_interval=0.5, clock=clock, width=10)
    bar.update(0.0, 0)
    # 200 steps of 0.01 s in 0.125 s of wall time each -> 8 steps/s, 0.08 sim-s per wall-s
    for k in range(1, 201):
        clock.now += 0.125
        bar.update(0.01 * k, k)
    bar.close()
    text = stream.getvalue()
    lines = [line for line in text.split("\r") if line]
    # first update + one every 4 updates (0.5 s of wall time) + the closing redraw
    assert len(lines) == 1 + 50 + 1
    last = lines[-1].rstrip("\n")
    assert text.endswith("\n")
    assert last.startswith("[##........] t=2.000/10.000 s  step 200  8 steps/s  ETA 0:01:40")
    for line in lines[1:]:
        assert "t=" in line and "steps/s" in line and "ETA" in line


def test_eta_and_format():
    assert format_duration(3725.2) == "1:02:05"
    assert format_duration(float("inf")) == "?:??:??"
    stream = FakeStream(tty=True)
    clock = FakeClock()
    bar = ProgressBar(1.0, stream=stream, clock=clock)
    bar.update(0.0, 0)
    assert "- steps/s  ETA ?:??:??" in stream.getvalue()


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"end_time": 0.0}, "end_time must be > 0"),
        ({"end_time": 1.0, "enabled": "sometimes"}, "enabled must be one of 'auto', 'always', 'never'"),
        ({"end_time": 1.0, "min_interval": -1}, "min_interval must be a finite number >= 0"),
    ],
)
def test_invalid_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ProgressBar(**kwargs)
