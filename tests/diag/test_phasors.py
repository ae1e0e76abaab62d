"""1X phasors over whole revolutions against known signals, filter compensation, binning, eq. 6.1."""

import numpy as np
import pytest

from diag.phasors import detect, operating_points, windows

RATE_HZ = 10_000.0


def encoder(speed_rpm_of_t, seconds):
    t = np.arange(int(seconds * RATE_HZ)) / RATE_HZ
    speed = speed_rpm_of_t(t)
    theta = np.cumsum(speed / 60.0 * 2 * np.pi / RATE_HZ)
    marks = np.zeros(t.size)
    marks[1:] = np.diff(np.floor(theta / (2 * np.pi))) > 0
    return t, speed, np.mod(theta, 2 * np.pi), marks, theta


def test_stationary_phasor_is_exact_and_offset_free():
    t, speed, angle, marks, theta = encoder(lambda t: np.full(t.size, 9000.0), 0.6)
    true = 2e-6 * np.exp(1.1j)
    x = np.real(true * np.exp(1j * theta)) + 5e-6  # plus an offset
    result = windows(t, speed, angle, marks, x[:, None])
    assert len(result) >= 8
    for w in result:
        assert w.phasors[0] == pytest.approx(true, rel=1e-3)
        assert w.quality[0] > 0.99 and w.speed_spread_rpm == pytest.approx(0.0)


def test_run_up_is_followed_in_the_angle_domain():
    t, speed, angle, marks, theta = encoder(lambda t: 8000.0 + 22.5 * 10 * t, 2.0)  # a fast 225 rpm/s ramp
    true = 1e-6 * np.exp(-0.4j)
    x = np.real(true * np.exp(1j * theta))
    for w in windows(t, speed, angle, marks, x[:, None], revolutions=4):
        assert w.phasors[0] == pytest.approx(true, rel=2e-3)
        assert w.speed_spread_rpm > 0


def test_filter_compensation_restores_the_time_reference():
    t, speed, angle, marks, theta = encoder(lambda t: np.full(t.size, 8000.0), 0.5)
    delay_s = 101 / RATE_HZ
    true = 1e-6
    delayed = np.real(true * np.exp(1j * (theta - 2 * np.pi * 8000 / 60 * delay_s)))
    response = lambda f: np.array([np.exp(-2j * np.pi * f * delay_s)])  # noqa: E731
    raw = windows(t, speed, angle, marks, delayed[:, None])[0].phasors[0]
    fixed = windows(t, speed, angle, marks, delayed[:, None], compensation=response)[0].phasors[0]
    assert abs(np.angle(raw, deg=True)) > 100
    assert fixed == pytest.approx(true, rel=1e-3)


def test_operating_points_drop_nan_windows_and_detection_follows_eq_6_1():
    t, speed, angle, marks, theta = encoder(lambda t: np.where(t < 0.5, 8000.0, 9000.0), 1.0)
    base = np.real(1e-6 * np.exp(1j * theta))
    signals = np.column_stack([base, base])
    signals[200, 1] = np.nan
    points, dropped = operating_points(windows(t, speed, angle, marks, signals), bin_rpm=100.0, max_spread_rpm=50.0)
    assert [round(p.speed_rpm) for p in points] == [8000, 9000]
    assert dropped == 2  # the window with the NaN and the one across the speed step
    reference, _ = operating_points(windows(t, speed, angle, marks, np.column_stack([base, base])), max_spread_rpm=50.0)
    event, crossed, deviation = detect(points, reference, threshold=1.0)
    assert not event and deviation[9000].max() < 1e-9
    doubled, _ = operating_points(windows(t, speed, angle, marks, 3.5 * np.column_stack([base, base])),
                                  max_spread_rpm=50.0)
    event, crossed, _ = detect(doubled, reference)
    assert event and crossed == [8000, 9000]


def lstsq_phasor(angle, x):
    """The 1X phasor of one window by numpy's least squares on [1, cos, sin]: the reference."""
    coeffs, *_ = np.linalg.lstsq(np.column_stack([np.ones(angle.size), np.cos(angle), np.sin(angle)]), x, rcond=None)
    return coeffs[1] - 1j * coeffs[2]


def test_too_few_marks_give_no_window_and_a_nan_angle_or_a_resting_shaft_drop_only_their_window():
    t, speed, angle, marks, theta = encoder(lambda t: np.full(t.size, 6000.0), 0.5)
    x = np.real(1e-6 * np.exp(0.3j) * np.exp(1j * theta))[:, None]
    assert windows(t[:300], speed[:300], angle[:300], marks[:300], x[:300], revolutions=8) == []
    edges = np.flatnonzero(marks > 0.5)
    angle = angle.copy()
    angle[edges[1] + 5] = np.nan  # a lost encoder sample in the first window
    angle[edges[3]:edges[4]] = angle[edges[3]]  # the third window: the shaft stands still at one angle
    result = windows(t, speed, angle, marks, x, revolutions=1)
    for k in (1, 3):  # no 1X without an angle or at one angle: NaN, so the window is dropped and counted
        assert np.isnan(result[k].phasors[0]) and result[k].quality[0] == 0.0
    for k in (0, 2, 4, 5):
        rows = slice(edges[k], edges[k + 1])
        assert result[k].phasors[0] == pytest.approx(lstsq_phasor(angle[rows], x[rows, 0]), rel=1e-9)


def test_warming_loads_the_phasor_and_estimator_kernels_before_a_run():
    """The diagnosis thread's kernels are compiled (or loaded) before the loop starts (rt.session.warm_diagnosis):
    a first call compiles holding the GIL, and mid-run that stalled a link's I/O threads past the watchdog."""
    from diag import estimation, phasors
    from dsp.synchronous import window_sums

    phasors.warm_kernels()
    estimation.warm_kernels()
    layouts = {signature[1].layout for signature in window_sums.signatures}
    assert {"C", "F"} <= layouts  # the loop's rows and rt-diag's columns
    for kernel in (estimation._huber_irls, estimation._irls, estimation._huber_irls_multi):
        assert kernel.signatures, kernel
