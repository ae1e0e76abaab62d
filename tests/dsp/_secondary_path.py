"""A synthetic resonant secondary path for closed-loop FxLMS tests, run sample by sample in Python."""

import numpy as np
import scipy.signal

from dsp import fxlms

RATE_HZ = 10_000.0


def resonance(freq_hz, damping, gain):
    """Discrete (bilinear) second-order low-pass resonance, as (b, a)."""
    w = 2 * np.pi * freq_hz
    return scipy.signal.bilinear([gain * w * w], [1.0, 2 * damping * w, w * w], RATE_HZ)


class ResonantPath:
    """paths[m][n] = (b, a) from actuator m to sensor n, plus one sample of transport delay."""

    def __init__(self, paths):
        self.paths = paths
        self.actuators = len(paths)
        self.sensors = len(paths[0])
        self.sos = np.array([[np.r_[b, a] for b, a in row] for row in paths])
        self.state = np.zeros((self.actuators, self.sensors, 2))
        self.previous = np.zeros(self.actuators)

    def table(self, grid_hz, phase_error_deg=0.0):
        """Lookup table of the true response (delay included), optionally rotated in phase."""
        response = np.zeros((grid_hz.size, self.actuators, self.sensors), dtype=complex)
        for m, row in enumerate(self.paths):
            for n, (b, a) in enumerate(row):
                _, h = scipy.signal.freqz(b, a, worN=grid_hz, fs=RATE_HZ)
                response[:, m, n] = h * np.exp(-2j * np.pi * grid_hz / RATE_HZ)
        return fxlms.SecondaryPathTable(grid_hz, response * np.exp(1j * np.radians(phase_error_deg)))

    def sense(self, disturbance):
        """Error sensors now: disturbance + paths driven by the previous tick's outputs."""
        e = np.array(disturbance, dtype=float)
        for m in range(self.actuators):
            for n in range(self.sensors):
                b0, b1, b2, _, a1, a2 = self.sos[m, n]
                z = self.state[m, n]
                x = self.previous[m]
                y = b0 * x + z[0]
                z[0] = b1 * x - a1 * y + z[1]
                z[1] = b2 * x - a2 * y
                e[n] += y
        return e


def run_closed_loop(path, table, params, disturbance, angle_rad, shaft_freq_hz, error_override=None):
    """Closed loop for len(angle_rad) ticks; returns errors (N, n), outputs (N, m), weights (N, m, 2)."""
    args = fxlms.kernel_table(table)
    scalars = params.kernel_scalars()
    weights = fxlms.make_state(table)
    ticks = angle_rad.shape[0]
    errors = np.zeros((ticks, path.sensors))
    outputs = np.zeros((ticks, path.actuators))
    history = np.zeros((ticks, path.actuators, 2))
    out = np.zeros(path.actuators)
    for k in range(ticks):
        e = path.sense(disturbance[k])
        if error_override is not None:
            e = error_override(k, e)
        fxlms.fxlms_step(*args, scalars, params.harmonic, weights, angle_rad[k], shaft_freq_hz[k], e, out)
        path.previous = out.copy()
        errors[k], outputs[k], history[k] = e, out, weights
    return errors, outputs, history
