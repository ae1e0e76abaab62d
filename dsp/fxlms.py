"""Narrowband MIMO FxLMS with a secondary-path lookup table (thesis appendix B, eqs B.1-B.6).

References are the sine and cosine of the *measured* shaft angle times the
harmonic order, so the controller follows speed changes without a frequency
estimate of its own::

    x0 = sin(h theta),  x1 = cos(h theta)                          (B.1, B.2)
    y_m = w0_m x0 + w1_m x1                          for actuator m (B.3)

The secondary path from actuator m to error sensor n is a complex value
S[m, n](f) read from a lookup table at the current excitation frequency
f = h * shaft frequency (linear interpolation of real and imaginary parts on
the table's grid). Filtering a reference through S is then a complex
multiplication: with S = Sr + j Si,

    x0f[m, n] = Sr x0 + Si x1,   x1f[m, n] = Sr x1 - Si x0

Weight update with leakage gamma and step mu (B.5, B.6)::

    w_m <- (1 - gamma) w_m - mu_m * sum_n xf[m, n] e_n

Sign convention: the error sensor measures e = d + S y (the controller's
output adds to the disturbance), so steepest descent on e^2 *subtracts*
mu xf e. The thesis writes "+ mu x_f e" with the actuator output applied
inverted; the two are the same algorithm.

Per-actuator weights: the thesis keeps one weight pair per (actuator,
sensor) and sums the outputs over sensors. Summing the thesis's per-pair
updates over n gives exactly the update above for w_m = sum_n w_mn, so one
pair per actuator computes the same output with n times fewer states.

Normalised step (optional): mu_m = mu / (eps + sum_n |S[m, n]|^2), which
makes the convergence rate independent of the path gain.

Safety inside the kernel: a non-finite error or angle leaves the weights
untouched and outputs 0 for that tick (status ``STATUS_BAD_INPUT``); a
frequency outside the table's grid freezes adaptation and keeps the output
(status ``STATUS_OUT_OF_TABLE``): the table says nothing about the path there.
Weights are flushed to zero below ``dsp._numerics.FLUSH_BELOW`` so a decaying
controller never computes on subnormal numbers.
"""

from dataclasses import dataclass

import numpy as np
from numba import njit

from dsp._checks import finite_number, positive_number, real_array, require
from dsp._numerics import flush

# The kernel's scalar vector (FxlmsParams.kernel_scalars), one position per name.
SCALARS = ("mu", "leakage", "normalized", "regularization")
MU, LEAKAGE, NORMALIZED, REGULARIZATION = range(len(SCALARS))

STATUS_OK = 0
STATUS_OUT_OF_TABLE = 1
STATUS_BAD_INPUT = 2


@dataclass(frozen=True)
class SecondaryPathTable:
    """Complex secondary path against frequency.

    ``freq_hz`` (F,) finite, >= 0, strictly increasing; ``response`` (F, m, n)
    complex, finite: the response of error sensor n to actuator m, in sensor
    units per actuator unit (e.g. m/V), at each frequency.
    """

    freq_hz: np.ndarray
    response: np.ndarray

    def __post_init__(self):
        freq = real_array(self.freq_hz, "freq_hz", ndim=1)
        require(bool(np.all(freq >= 0.0)), "freq_hz must be >= 0")
        require(bool(np.all(np.diff(freq) > 0.0)), "freq_hz must be strictly increasing")
        response = np.asarray(self.response)
        require(
            response.dtype.kind in "biufc",
            f"response must be a numeric array, got dtype {response.dtype}",
        )
        response = np.ascontiguousarray(response, dtype=np.complex128)
        require(
            response.ndim == 3 and response.shape[0] == freq.shape[0],
            f"response must have shape (len(freq_hz), actuators, sensors) = ({freq.shape[0]}, m, n), "
            f"got {response.shape}",
        )
        require(
            response.shape[1] >= 1 and response.shape[2] >= 1,
            f"response needs at least one actuator and one sensor, got {response.shape}",
        )
        require(bool(np.all(np.isfinite(response))), "response must be finite (no NaN or Inf)")
        freq.setflags(write=False)
        response.setflags(write=False)
        object.__setattr__(self, "freq_hz", freq)
        object.__setattr__(self, "response", response)

    @property
    def actuators(self):
        return self.response.shape[1]

    @property
    def sensors(self):
        return self.response.shape[2]

    def at(self, freq_hz):
        """Interpolated response (m, n) at one frequency inside the grid."""
        f = finite_number(freq_hz, "freq_hz")
        require(
            self.freq_hz[0] <= f <= self.freq_hz[-1],
            f"freq_hz {f:g} lies outside the table's grid "
            f"[{self.freq_hz[0]:g}, {self.freq_hz[-1]:g}] Hz",
        )
        out = np.empty(self.response.shape[1:], dtype=complex)
        for m in range(self.actuators):
            for n in range(self.sensors):
                out[m, n] = np.interp(f, self.freq_hz, self.response[:, m, n].real) + 1j * np.interp(
                    f, self.freq_hz, self.response[:, m, n].imag
                )
        return out


@dataclass(frozen=True)
class FxlmsParams:
    """``mu`` > 0 (step), ``gamma`` in [0, 1) (leakage), ``normalized`` step,
    ``regularization`` > 0 (eps of the normalised step, in |S|^2 units),
    ``harmonic`` >= 1 (order of the shaft angle the references follow)."""

    mu: float
    gamma: float = 0.0
    normalized: bool = False
    regularization: float = 1e-12
    harmonic: int = 1

    def __post_init__(self):
        positive_number(self.mu, "mu")
        gamma = finite_number(self.gamma, "gamma")
        require(0.0 <= gamma < 1.0, f"gamma must lie in [0, 1), got {self.gamma!r}")
        require(isinstance(self.normalized, (bool, np.bool_)), "normalized must be a bool")
        positive_number(self.regularization, "regularization")
        require(
            isinstance(self.harmonic, (int, np.integer)) and not isinstance(self.harmonic, bool)
            and self.harmonic >= 1,
            f"harmonic must be an integer >= 1, got {self.harmonic!r}",
        )

    def kernel_scalars(self):
        """(4,) in the order of :data:`SCALARS`: [mu, gamma (leakage), normalized (0/1), regularization]."""
        return np.array([self.mu, self.gamma, 1.0 if self.normalized else 0.0, self.regularization])


def kernel_table(table):
    """(freq_hz (F,), real (F, m, n), imag (F, m, n)) float64 arrays for the kernel."""
    return (
        table.freq_hz,
        np.ascontiguousarray(table.response.real),
        np.ascontiguousarray(table.response.imag),
    )


def make_state(table):
    """Weights (m, 2) float64, all zero: column 0 multiplies sin, column 1 cos."""
    return np.zeros((table.actuators, 2))


def reset(weights):
    weights[:] = 0.0


@njit(cache=True, nogil=True)
def _all_finite(angle_rad, shaft_freq_hz, error):
    finite = np.isfinite(angle_rad) and np.isfinite(shaft_freq_hz)
    for n in range(error.shape[0]):
        if not np.isfinite(error[n]):
            finite = False
    return finite


@njit(cache=True, nogil=True)
def _grid_position(freq_grid, frequency):
    """(inside, lower, upper, weight) of ``frequency`` on the grid, for linear interpolation."""
    last = freq_grid.shape[0] - 1
    if frequency < freq_grid[0] or frequency > freq_grid[last]:
        return False, 0, 0, 0.0
    if last == 0:
        return True, 0, 0, 0.0
    upper = min(max(np.searchsorted(freq_grid, frequency), 1), last)
    weight = (frequency - freq_grid[upper - 1]) / (freq_grid[upper] - freq_grid[upper - 1])
    return True, upper - 1, upper, weight


@njit(cache=True, nogil=True)
def _adapt(path_re, path_im, lower, upper, weight, scalars, weights, x0, x1, error):
    """Eqs B.5/B.6 for every actuator, with the table interpolated at (lower, upper, weight)."""
    mu = scalars[MU]
    keep = 1.0 - scalars[LEAKAGE]
    for m in range(weights.shape[0]):
        gradient0 = 0.0
        gradient1 = 0.0
        power = 0.0
        for n in range(error.shape[0]):
            sr = path_re[lower, m, n] + weight * (path_re[upper, m, n] - path_re[lower, m, n])
            si = path_im[lower, m, n] + weight * (path_im[upper, m, n] - path_im[lower, m, n])
            # A tiny error would make subnormal intermediate products; it carries no information.
            e = flush(error[n])
            gradient0 += (sr * x0 + si * x1) * e
            gradient1 += (sr * x1 - si * x0) * e
            power += sr * sr + si * si
        step = mu
        if scalars[NORMALIZED] != 0.0:
            step = mu / (scalars[REGULARIZATION] + power)
        weights[m, 0] = flush(keep * weights[m, 0] - step * gradient0)
        weights[m, 1] = flush(keep * weights[m, 1] - step * gradient1)


@njit(cache=True, nogil=True)
def fxlms_step(freq_grid, path_re, path_im, scalars, harmonic, weights,
               angle_rad, shaft_freq_hz, error, out):
    """One tick: output from the present weights, then the weight update from ``error``.

    freq_grid (F,), path_re/path_im (F, m, n), scalars (4,) from
    :meth:`FxlmsParams.kernel_scalars`, harmonic int, weights (m, 2) in place,
    angle_rad and shaft_freq_hz scalars (measured shaft angle and speed),
    error (n,) the error sensors this tick, out (m,) the actuator outputs.
    Returns a ``STATUS_*`` code.
    """
    if not _all_finite(angle_rad, shaft_freq_hz, error):
        out[:] = 0.0
        return STATUS_BAD_INPUT
    x0 = np.sin(harmonic * angle_rad)
    x1 = np.cos(harmonic * angle_rad)
    for m in range(weights.shape[0]):
        out[m] = weights[m, 0] * x0 + weights[m, 1] * x1
    inside, lower, upper, weight = _grid_position(freq_grid, harmonic * abs(shaft_freq_hz))
    if not inside:
        return STATUS_OUT_OF_TABLE
    _adapt(path_re, path_im, lower, upper, weight, scalars, weights, x0, x1, error)
    return STATUS_OK


@njit(cache=True, nogil=True)
def fxlms_run(freq_grid, path_re, path_im, scalars, harmonic, weights,
              angle_rad, shaft_freq_hz, error, out, status):
    """``fxlms_step`` over arrays: angle_rad (N,), shaft_freq_hz (N,), error (N, n) -> out (N, m), status (N,).

    The step's few lines are composed here again rather than calling
    ``fxlms_step`` per tick: that call is not inlined and measured 110 ns
    against 40 ns. ``tests/dsp/test_fxlms.py`` asserts both are identical.
    """
    error_row = np.empty(error.shape[1])
    for k in range(angle_rad.shape[0]):
        for n in range(error.shape[1]):
            error_row[n] = error[k, n]
        if not _all_finite(angle_rad[k], shaft_freq_hz[k], error_row):
            out[k, :] = 0.0
            status[k] = STATUS_BAD_INPUT
            continue
        x0 = np.sin(harmonic * angle_rad[k])
        x1 = np.cos(harmonic * angle_rad[k])
        for m in range(weights.shape[0]):
            out[k, m] = weights[m, 0] * x0 + weights[m, 1] * x1
        inside, lower, upper, weight = _grid_position(freq_grid, harmonic * abs(shaft_freq_hz[k]))
        if not inside:
            status[k] = STATUS_OUT_OF_TABLE
            continue
        _adapt(path_re, path_im, lower, upper, weight, scalars, weights, x0, x1, error_row)
        status[k] = STATUS_OK


def run_open_loop(params, table, angle_rad, shaft_freq_hz, error, weights=None):
    """Run the kernel over recorded inputs (the error does not react to the output).

    angle_rad (N,), shaft_freq_hz (N,), error (N, n). Returns (out (N, m),
    status (N,) int64, weights (m, 2)). For closed loops call
    :func:`fxlms_step` each tick with the freshly measured error.
    """
    require(isinstance(params, FxlmsParams), "params must be an FxlmsParams")
    require(isinstance(table, SecondaryPathTable), "table must be a SecondaryPathTable")
    angle = real_array(angle_rad, "angle_rad", ndim=1, finite=False)
    freq = real_array(shaft_freq_hz, "shaft_freq_hz", ndim=1, finite=False)
    errors = real_array(error, "error", ndim=2, finite=False)
    require(
        angle.shape == freq.shape and errors.shape == (angle.shape[0], table.sensors),
        f"angle_rad and shaft_freq_hz must have shape (N,) and error (N, {table.sensors}), got "
        f"{angle.shape}, {freq.shape} and {errors.shape}",
    )
    if weights is None:
        weights = make_state(table)
    require(
        weights.shape == (table.actuators, 2) and weights.dtype == np.float64,
        f"weights must be float64 of shape ({table.actuators}, 2), got {weights.shape}",
    )
    out = np.empty((angle.shape[0], table.actuators))
    status = np.empty(angle.shape[0], dtype=np.int64)
    fxlms_run(*kernel_table(table), params.kernel_scalars(), params.harmonic, weights,
              angle, freq, errors, out, status)
    return out, status, weights
