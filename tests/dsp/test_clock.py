"""The compiled monotonic clock agrees with Python's and sleeps to absolute deadlines (no speed asserted)."""

import time

from dsp.clock import monotonic_ns, sleep_until_ns, wait_until_ns


def test_compiled_clock_is_the_monotonic_clock():
    monotonic_ns()
    before = time.monotonic_ns()
    value = monotonic_ns()
    after = time.monotonic_ns()
    assert before <= value <= after


def test_sleep_and_wait_never_return_before_the_deadline():
    sleep_until_ns(0)
    wait_until_ns(0, 0)
    for spin in (0, 50_000, 10_000_000):
        deadline = monotonic_ns() + 2_000_000
        assert wait_until_ns(deadline, spin) >= deadline
    deadline = monotonic_ns() + 1_000_000
    assert sleep_until_ns(deadline) == 0 and monotonic_ns() >= deadline
