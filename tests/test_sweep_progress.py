"""quadopt.sweep.progress: the counts (done, failed, already finished, remaining), the rate in
tasks per minute and when the line is printed, on a clock the test sets."""

import io

import pytest

from quadopt.sweep import progress


class Clock:
    def __init__(self, t=100.0):
        self.t = t

    def perf_counter(self):
        return self.t


class Stream(io.StringIO):
    """A stream that counts its flushes: a line must reach a log file or pipe when printed."""

    def __init__(self):
        super().__init__()
        self.flushes = 0

    def flush(self):
        self.flushes += 1
        super().flush()


@pytest.fixture
def clock(monkeypatch):
    c = Clock()
    monkeypatch.setattr(progress, "time", c)
    return c


def test_counts_and_remaining(clock):
    p = progress.Progress(10, skipped=3, stream=None)
    assert (p.total, p.skipped, p.done, p.failed, p.remaining) == (10, 3, 0, 0, 7)
    for status in ("solved", "tracked", "failed", "error", "lost"):
        p.update({"status": status})
    p.update({})  # a row without a status did not succeed
    assert (p.done, p.failed, p.remaining) == (6, 4, 1)
    assert progress.Progress(4, stream=None).remaining == 4  # nothing skipped by default


def test_the_rate_is_tasks_per_minute_since_the_start(clock):
    p = progress.Progress(100, stream=None)
    assert p.rate_per_min() == 0.0  # no time has passed: no rate, not a division by zero
    clock.t += 30.0
    assert p.rate_per_min() == 0.0
    for _ in range(5):
        p.update({"status": "solved"})
    assert p.rate_per_min() == pytest.approx(10.0)  # 5 tasks in half a minute
    clock.t += 90.0
    assert p.rate_per_min() == pytest.approx(2.5)  # 5 in two minutes
    q = progress.Progress(100, skipped=40, stream=None)  # tasks from earlier runs are not this run's rate
    q.update({"status": "solved"})
    clock.t += 6.0
    assert q.rate_per_min() == pytest.approx(10.0)


def test_the_line_names_every_count(clock):
    p = progress.Progress(12, skipped=2, stream=None, name="hop-grid")
    p.update({"status": "solved"})
    p.update({"status": "failed"})
    clock.t += 60.0
    assert p.line() == "hop-grid: 4/12 done (1 failed, 2 already finished), 8 remaining, 2.0 tasks/min"
    q = progress.Progress(3, stream=None)
    assert q.line() == "sweep: 0/3 done (0 failed), 3 remaining, 0.0 tasks/min"  # the default name, none skipped


def test_a_line_is_printed_at_most_every_every_s_and_always_at_the_end(clock):
    s = Stream()
    p = progress.Progress(5, stream=s, every_s=2.0, name="n")
    p.update({"status": "solved"})  # the first row: a line at once
    assert s.getvalue().splitlines() == ["n: 1/5 done (0 failed), 4 remaining, 0.0 tasks/min"]
    clock.t += 1.999
    p.update({"status": "solved"})  # too soon
    assert len(s.getvalue().splitlines()) == 1
    clock.t += 0.001  # exactly every_s after the last line
    p.update({"status": "failed"})
    assert len(s.getvalue().splitlines()) == 2
    clock.t += 0.5
    p.update({"status": "solved"})  # too soon again: the last line's time, not the first's, counts
    assert len(s.getvalue().splitlines()) == 2
    clock.t += 0.5
    p.update({"status": "solved"})  # the last task: printed though only 1 s passed
    lines = s.getvalue().splitlines()
    assert len(lines) == 3 and lines[-1].startswith("n: 5/5 done (1 failed), 0 remaining, ")
    assert s.flushes >= 3


def test_the_first_line_comes_at_once_even_for_a_long_interval(clock):
    s = Stream()
    p = progress.Progress(3, stream=s, every_s=60.0)
    p.update({"status": "solved"})
    assert s.getvalue() == "sweep: 1/3 done (0 failed), 2 remaining, 0.0 tasks/min\n" and s.flushes >= 1
    clock.t += 59.0
    p.update({"status": "solved"})
    assert s.getvalue().count("\n") == 1
    clock.t += 1.0
    p.update({"status": "solved"})
    assert s.getvalue().count("\n") == 2


def test_the_default_interval_is_two_seconds(clock):
    s = Stream()
    p = progress.Progress(10, stream=s)
    p.update({"status": "solved"})
    clock.t += 1.9
    p.update({"status": "solved"})
    assert s.getvalue().count("\n") == 1
    clock.t += 0.1
    p.update({"status": "solved"})
    assert s.getvalue().count("\n") == 2


def test_say_prints_name_and_text_and_nothing_without_a_stream(clock):
    s = Stream()
    p = progress.Progress(1, stream=s, name="grid")
    p.say("6 tasks on 2 workers")
    assert s.getvalue() == "grid: 6 tasks on 2 workers\n" and s.flushes == 1
    quiet = progress.Progress(1, stream=None)
    quiet.say("nothing")
    quiet.update({"status": "solved"})  # no stream, no error
    assert quiet.done == 1


def test_the_rate_within_the_first_second(clock):
    p = progress.Progress(10, stream=None)
    clock.t += 0.5
    p.update({"status": "solved"})
    assert p.rate_per_min() == pytest.approx(120.0)  # one task in half a second


def test_only_differences_of_the_clock_count(monkeypatch):
    # perf_counter's zero is undefined (only differences are valid): a clock far below zero behaves the same
    c = Clock(t=-1000.0)
    monkeypatch.setattr(progress, "time", c)
    s = Stream()
    p = progress.Progress(3, stream=s, every_s=2.0)
    p.update({"status": "solved"})
    assert s.getvalue().count("\n") == 1
    c.t += 1.0
    p.update({"status": "solved"})
    assert s.getvalue().count("\n") == 1
    c.t += 1.0
    assert p.rate_per_min() == pytest.approx(60.0)
