"""Ellipse model of the piezo stack's hysteretic charge-voltage loop (thesis section 4.3.3, Fig 4.7).

Driven by a sine, a lossy capacitor traces an ellipse in the (voltage,
charge) plane. With ``u = U0 + A cos(wt)`` the electrical charge is
``q = Q0 + C' A [cos(wt) + tan(delta) sin(wt)]``: ``C'`` (farad) is the
equivalent capacitance, the slope of the line through the loop's voltage
extremes, and ``delta`` the loss angle by which charge lags voltage
(``tan(delta)`` is the ratio of the loop's half-height at the centre voltage
to ``C' A``). :func:`fit_ellipse` fits the conic to measured samples;
:class:`HysteresisTable` holds fits over several drive amplitudes, because a
stack's permittivity grows with amplitude.

In the loop both voltage and charge are band-passed, so the centre drops
out and the model becomes, per sample,

    q_elec = C'(A) * (u + tan(delta(A)) * u_quadrature)

with ``u_quadrature`` the Hilbert transform of the filtered voltage
(``dsp.fir.quadrature_taps``), ``A = |u + j u_quadrature|`` its instantaneous
amplitude and ``C'(A), delta(A)`` interpolated linearly in the table
(clamped at its ends). A one-row table with zero loss is the linear
capacitance variant the thesis compared against.
"""

from dataclasses import dataclass

import numpy as np
import scipy.optimize
from numba import njit

from dsp._checks import positive_number, real_array, require


@dataclass(frozen=True)
class EllipseFit:
    """One fitted loop. Voltages in V, charges in C, angles in rad.

    ``semi_major_v``, ``semi_minor_v`` and ``tilt_rad`` describe the ellipse in
    the plane (voltage, charge / capacitance_f), where both axes are volts and
    the geometry means something (in raw V-C units the tilt would only reflect
    the choice of units). ``residual_rms_c`` is the RMS vertical distance of
    the samples from the nearer branch of the fitted ellipse.
    """

    centre_voltage_v: float
    centre_charge_c: float
    amplitude_voltage_v: float
    amplitude_charge_c: float
    capacitance_f: float
    loss_angle_rad: float
    semi_major_v: float
    semi_minor_v: float
    tilt_rad: float
    residual_rms_c: float
    samples: int

    @property
    def loss_tangent(self):
        return float(np.tan(self.loss_angle_rad))

    def charge_c(self, voltage_v, quadrature_v):
        """Model charge for a centred voltage and its quadrature (both V), plus the centre charge."""
        return self.centre_charge_c + self.capacitance_f * (
            np.asarray(voltage_v) + self.loss_tangent * np.asarray(quadrature_v)
        )


def _fit_conic(x, y):
    """Direct least-squares ellipse fit (Fitzgibbon, in Halir-Flusser's stable form).

    Returns conic coefficients (a, b, c, d, e, f) of a x^2 + b xy + c y^2 + d x + e y + f = 0,
    or None if no ellipse fits.
    """
    d1 = np.column_stack([x * x, x * y, y * y])
    d2 = np.column_stack([x, y, np.ones_like(x)])
    s1 = d1.T @ d1
    s2 = d1.T @ d2
    s3 = d2.T @ d2
    try:
        t = -np.linalg.solve(s3, s2.T)
    except np.linalg.LinAlgError:
        return None
    m = s1 + s2 @ t
    m = np.array([m[2] / 2.0, -m[1], m[0] / 2.0])
    eigenvalues, eigenvectors = np.linalg.eig(m)
    eigenvectors = np.real(eigenvectors)
    condition = 4.0 * eigenvectors[0] * eigenvectors[2] - eigenvectors[1] ** 2
    candidates = np.flatnonzero(condition > 0.0)
    if candidates.size == 0:
        return None
    a1 = eigenvectors[:, candidates[0]]
    return np.concatenate([a1, t @ a1])


FIT_METHODS = ("harmonic", "conic")


def _dominant_cycles_per_sample(x):
    """Fundamental frequency of ``x`` in cycles per sample: FFT peak, refined by least squares."""
    n = x.shape[0]
    spectrum = np.abs(np.fft.rfft(x - x.mean(), 8 * n))
    spectrum[0] = 0.0
    peak = np.argmax(spectrum) / (8.0 * n)
    index = np.arange(n)

    def residual(cycles):
        basis = np.column_stack(
            [np.ones(n), np.cos(2 * np.pi * cycles * index), np.sin(2 * np.pi * cycles * index)]
        )
        coeffs, *_ = np.linalg.lstsq(basis, x, rcond=None)
        return float(np.sum((x - basis @ coeffs) ** 2))

    bounds = (max(peak - 1.0 / n, 0.5 / n), min(peak + 1.0 / n, 0.5))
    result = scipy.optimize.minimize_scalar(residual, bounds=bounds, method="bounded",
                                            options={"xatol": 1e-6 / n})
    return float(result.x)


def _harmonic_form(voltage, charge):
    """Centre and centred quadratic form from a joint sinusoid fit at the fundamental.

    Returns (u0, q0, qa, qb, qc, tan_loss_sign) with qa u^2 + qb u q + qc q^2 = 1.
    """
    n = voltage.shape[0]
    cycles = _dominant_cycles_per_sample(voltage)
    require(
        cycles * n >= 2.0,
        f"voltage_v must cover at least 2 periods of its fundamental, got {cycles * n:.2f}",
    )
    phase = 2 * np.pi * cycles * np.arange(n)
    basis = np.column_stack([np.ones(n), np.cos(phase), np.sin(phase)])
    (u0, uc, us), *_ = np.linalg.lstsq(basis, voltage, rcond=None)
    (q0, qcos, qsin), *_ = np.linalg.lstsq(basis, charge, rcond=None)
    # x(t) = Re(Z e^{j phase}) with Z = cos - j sin coefficient
    u_phasor = uc - 1j * us
    q_phasor = qcos - 1j * qsin
    p = np.array([u_phasor.real, q_phasor.real])
    r = np.array([-u_phasor.imag, -q_phasor.imag])
    spread = np.outer(p, p) + np.outer(r, r)
    require(abs(np.linalg.det(spread)) > 0.0, "the voltage/charge samples do not lie on an ellipse")
    form = np.linalg.inv(spread)
    ratio = q_phasor / u_phasor
    return u0, q0, form[0, 0], 2.0 * form[0, 1], form[1, 1], float(-np.sign(ratio.imag) or 1.0)


def _conic_form(voltage, charge):
    """Centre and centred quadratic form from the direct algebraic conic fit."""
    u_mean, q_mean = voltage.mean(), charge.mean()
    u_scale, q_scale = voltage.std(), charge.std()
    xn = (voltage - u_mean) / u_scale
    yn = (charge - q_mean) / q_scale
    conic = _fit_conic(xn, yn)
    require(conic is not None, "the voltage/charge samples do not lie on an ellipse")
    a, b, c, d, e, f = conic
    discriminant = b * b - 4.0 * a * c
    require(discriminant < 0.0, "the voltage/charge samples do not lie on an ellipse")
    xc = (2.0 * c * d - b * e) / discriminant
    yc = (2.0 * a * e - b * d) / discriminant
    level = a * xc * xc + b * xc * yc + c * yc * yc + d * xc + e * yc + f
    require(level != 0.0 and -level / a > 0.0, "the voltage/charge samples do not lie on an ellipse")
    u0 = u_mean + xc * u_scale
    q0 = q_mean + yc * q_scale
    x = voltage - u0
    y = charge - q0
    signed_area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    return (
        u0,
        q0,
        -a / level / u_scale**2,
        -b / level / (u_scale * q_scale),
        -c / level / q_scale**2,
        1.0 if signed_area >= 0.0 else -1.0,
    )


def fit_ellipse(voltage_v, charge_c, method="harmonic"):
    """Fit the ellipse of a hysteresis loop; returns an :class:`EllipseFit`.

    ``voltage_v`` and ``charge_c``: equal-shape (n,) arrays, n >= 6, finite,
    uniformly sampled and in time order. ``method``:

    - ``"harmonic"`` (default): both signals are fitted by least squares as
      sinusoids at the voltage's fundamental (found by FFT and refined); the
      ellipse is the pair of fitted sinusoids. Unbiased under white noise;
      needs at least 2 periods. For a loop richer than an ellipse it gives
      the fundamental-frequency ellipse.
    - ``"conic"``: direct algebraic least-squares conic fit (Fitzgibbon, in
      Halir-Flusser's stable form). Needs no time order for the shape, but
      is biased by noise (the loss angle reads ~0.8 % high at 0.13 % noise).

    The loss angle is positive when charge lags voltage (every passive
    dielectric). Raises ValueError naming the rule when the input cannot
    describe a loop.
    """
    voltage = real_array(voltage_v, "voltage_v", ndim=1, min_length=6)
    charge = real_array(charge_c, "charge_c", ndim=1, min_length=6)
    require(
        voltage.shape == charge.shape,
        f"voltage_v and charge_c must have the same shape, got {voltage.shape} and {charge.shape}",
    )
    require(method in FIT_METHODS, f"method must be one of {FIT_METHODS}, got {method!r}")
    require(voltage.std() > 0.0, "voltage_v must vary (a constant voltage traces no loop)")
    require(charge.std() > 0.0, "charge_c must vary (a constant charge traces no loop)")
    if method == "harmonic":
        centre_voltage, centre_charge, qa, qb, qc, loss_sign = _harmonic_form(voltage, charge)
    else:
        centre_voltage, centre_charge, qa, qb, qc, loss_sign = _conic_form(voltage, charge)

    determinant = 4.0 * qa * qc - qb * qb
    require(determinant > 0.0 and qc > 0.0, "the voltage/charge samples do not lie on an ellipse")
    amplitude_voltage = float(np.sqrt(4.0 * qc / determinant))
    amplitude_charge = float(np.sqrt(4.0 * qa / determinant))
    capacitance = -qb / (2.0 * qc)  # slope of the line through the voltage extremes
    require(
        capacitance > 0.0,
        f"the fitted capacitance is {capacitance:.3g} F <= 0: voltage_v and charge_c "
        "must use the same sign convention",
    )
    half_height = 1.0 / np.sqrt(qc)  # charge half-height at the centre voltage
    loss_angle = float(np.arctan(half_height / (capacitance * amplitude_voltage))) * loss_sign

    # Geometry in the plane (voltage, charge / C'), both axes in volts.
    scaled = np.array([[qa, qb * capacitance / 2.0], [qb * capacitance / 2.0, qc * capacitance**2]])
    eigenvalues, eigenvectors = np.linalg.eigh(scaled)
    major_axis = eigenvectors[:, 0]
    tilt = float(np.arctan2(major_axis[1], major_axis[0]))
    if tilt > np.pi / 2:
        tilt -= np.pi
    elif tilt <= -np.pi / 2:
        tilt += np.pi

    x = voltage - centre_voltage
    y = charge - centre_charge
    root = np.sqrt(np.maximum(qb * qb * x * x - 4.0 * qc * (qa * x * x - 1.0), 0.0))
    upper = (-qb * x + root) / (2.0 * qc)
    lower = (-qb * x - root) / (2.0 * qc)
    nearest = np.where(np.abs(y - upper) <= np.abs(y - lower), upper, lower)
    return EllipseFit(
        centre_voltage_v=float(centre_voltage),
        centre_charge_c=float(centre_charge),
        amplitude_voltage_v=amplitude_voltage,
        amplitude_charge_c=amplitude_charge,
        capacitance_f=float(capacitance),
        loss_angle_rad=loss_angle,
        semi_major_v=float(1.0 / np.sqrt(eigenvalues[0])),
        semi_minor_v=float(1.0 / np.sqrt(eigenvalues[1])),
        tilt_rad=tilt,
        residual_rms_c=float(np.sqrt(np.mean((y - nearest) ** 2))),
        samples=int(voltage.shape[0]),
    )


@dataclass(frozen=True)
class HysteresisTable:
    """Equivalent capacitance and loss angle against drive amplitude, for the reconstruction.

    ``amplitude_v`` (k,) strictly increasing, > 0 (0-peak voltage amplitude);
    ``capacitance_f`` (k,) > 0; ``loss_angle_rad`` (k,) in [0, pi/2).
    Between rows both are interpolated linearly, outside they are held.
    """

    amplitude_v: np.ndarray
    capacitance_f: np.ndarray
    loss_angle_rad: np.ndarray

    def __post_init__(self):
        amplitude = real_array(self.amplitude_v, "amplitude_v", ndim=1)
        capacitance = real_array(self.capacitance_f, "capacitance_f", ndim=1)
        loss = real_array(self.loss_angle_rad, "loss_angle_rad", ndim=1)
        require(
            amplitude.shape == capacitance.shape == loss.shape,
            f"amplitude_v, capacitance_f and loss_angle_rad must have equal lengths, got "
            f"{amplitude.shape[0]}, {capacitance.shape[0]}, {loss.shape[0]}",
        )
        require(bool(np.all(amplitude > 0.0)), "amplitude_v must be > 0 in every row")
        require(
            bool(np.all(np.diff(amplitude) > 0.0)),
            "amplitude_v must be strictly increasing (one fit per distinct amplitude)",
        )
        require(
            bool(np.all(capacitance > 0.0)),
            "capacitance_f must be > 0 in every row (a negative capacitance is unphysical)",
        )
        require(
            bool(np.all((loss >= 0.0) & (loss < np.pi / 2))),
            "loss_angle_rad must lie in [0, pi/2) in every row",
        )
        for name, value in (("amplitude_v", amplitude), ("capacitance_f", capacitance), ("loss_angle_rad", loss)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @classmethod
    def linear(cls, capacitance_f):
        """The linear-capacitance variant: one capacitance, no loss, at every amplitude."""
        positive_number(capacitance_f, "capacitance_f")
        return cls(np.array([1.0]), np.array([float(capacitance_f)]), np.array([0.0]))

    @classmethod
    def from_fits(cls, fits):
        """A table from :class:`EllipseFit` objects (any order; sorted by amplitude)."""
        fits = sorted(fits, key=lambda fit: fit.amplitude_voltage_v)
        require(len(fits) >= 1, "a hysteresis table needs at least one fit")
        return cls(
            np.array([fit.amplitude_voltage_v for fit in fits]),
            np.array([fit.capacitance_f for fit in fits]),
            np.array([fit.loss_angle_rad for fit in fits]),
        )

    def kernel_table(self):
        """(3, k) float64 rows [amplitude_v, capacitance_f, tan(loss_angle)] for the kernels."""
        return np.ascontiguousarray(
            np.vstack([self.amplitude_v, self.capacitance_f, np.tan(self.loss_angle_rad)])
        )

    def electrical_charge_c(self, voltage_v, quadrature_v):
        """The model of the module docstring over arrays (no centre): q_elec in C."""
        voltage = np.asarray(voltage_v, dtype=np.float64)
        quadrature = np.asarray(quadrature_v, dtype=np.float64)
        amplitude = np.hypot(voltage, quadrature)
        capacitance = np.interp(amplitude, self.amplitude_v, self.capacitance_f)
        tan_loss = np.interp(amplitude, self.amplitude_v, np.tan(self.loss_angle_rad))
        return capacitance * (voltage + tan_loss * quadrature)


def fit_table(runs, method="harmonic"):
    """Fit one ellipse per ``(voltage_v, charge_c)`` run and tabulate them by amplitude.

    Returns ``(table, fits)``: the :class:`HysteresisTable` and the fits, sorted
    by amplitude, so their residuals can be reported.
    """
    fits = sorted((fit_ellipse(u, q, method) for u, q in runs), key=lambda fit: fit.amplitude_voltage_v)
    require(len(fits) >= 1, "fit_table needs at least one (voltage_v, charge_c) run")
    return HysteresisTable.from_fits(fits), fits


@njit(cache=True, nogil=True)
def electrical_charge(table, voltage_v, quadrature_v):
    """Per-sample electrical charge (C) of the ellipse model.

    table: (3, k) C-contiguous, from :meth:`HysteresisTable.kernel_table`;
    voltage_v and quadrature_v: the filtered voltage and its quadrature (V).
    """
    return electrical_charge_of(table.reshape((1, table.shape[0], table.shape[1])), 0, voltage_v, quadrature_v)


@njit(cache=True, nogil=True, inline="always")
def electrical_charge_of(tables, index, voltage_v, quadrature_v):
    """:func:`electrical_charge` with table ``index`` of a stack ``tables`` (n, 3, k) (no per-call view)."""
    amplitude = np.sqrt(voltage_v * voltage_v + quadrature_v * quadrature_v)
    rows = tables.shape[2]
    if rows == 1 or amplitude <= tables[index, 0, 0]:
        capacitance = tables[index, 1, 0]
        tan_loss = tables[index, 2, 0]
    elif amplitude >= tables[index, 0, rows - 1]:
        capacitance = tables[index, 1, rows - 1]
        tan_loss = tables[index, 2, rows - 1]
    else:
        upper = 1
        while tables[index, 0, upper] < amplitude:
            upper += 1
        lower = upper - 1
        weight = (amplitude - tables[index, 0, lower]) / (tables[index, 0, upper] - tables[index, 0, lower])
        capacitance = tables[index, 1, lower] + weight * (tables[index, 1, upper] - tables[index, 1, lower])
        tan_loss = tables[index, 2, lower] + weight * (tables[index, 2, upper] - tables[index, 2, lower])
    return capacitance * (voltage_v + tan_loss * quadrature_v)
