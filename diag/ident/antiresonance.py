"""Anti-resonance of an actuator from its voltage-to-strain (or voltage-to-virtual) FRF (thesis section 4.3.3).

At an anti-resonance the structure hardly deforms, so the stack's charge is
electrical only: where the permittivity is identified. The thesis could use
2H (a pronounced notch at 110 Hz) but not 3H (damped). This module finds the
notch and says how pronounced it is:

- candidates are the local minima of |H| in the band; each one's **depth**
  is how far it lies below the *lower* of the two highest points on either
  side up to the neighbouring minima (dB): a notch beside a resonance is
  judged by its shallower flank;
- the deepest candidate is refined by a parabola through log |H| at its bin
  and the two neighbours (a fraction of a bin);
- the **phase swing** across it (flank to flank) is near 180 deg for an
  undamped zero pair, smaller the more damped it is;
- ``pronounced`` = depth >= ``min_depth_db``. The default, 5 dB, is where
  the IMS rig's model separates the two as the thesis did: 2H's notch is
  6 dB deep (the stack elongates half as much as on its flank), 3H's 2.9 dB.
"""

from dataclasses import dataclass

import numpy as np

from diag.ident.documents import read_document, write_document
from diag.ident.frf import FrfInputError, refined_extremum_hz

DEFAULT_MIN_DEPTH_DB = 5.0


@dataclass(frozen=True)
class AntiResonance:
    freq_hz: float
    depth_db: float
    flank_peaks_hz: tuple
    phase_swing_deg: float
    coherence: float
    pronounced: bool
    min_depth_db: float

    def describe(self):
        verdict = "pronounced" if self.pronounced else f"NOT pronounced (below {self.min_depth_db:g} dB)"
        return (f"anti-resonance at {self.freq_hz:.2f} Hz, {self.depth_db:.1f} dB deep, phase swing "
                f"{self.phase_swing_deg:.0f} deg, coherence {self.coherence:.2f} there: {verdict}")


ANTIRESONANCE_FORMAT = "rotorsense-antiresonance-1"


def save_antiresonance(found, actuator, sensor, recording, path):
    """Write an :class:`AntiResonance` as the file rt-identify permittivity reads."""
    write_document(path, ANTIRESONANCE_FORMAT, {"actuator": actuator, "sensor": sensor, "recording": str(recording),
                                                **found.__dict__})


def load_antiresonance(path):
    """The dict of an anti-resonance file."""
    return read_document(path, ANTIRESONANCE_FORMAT)


def find_antiresonance(freq_hz, response, lo_hz, hi_hz, coherence=None, min_depth_db=DEFAULT_MIN_DEPTH_DB):
    """The deepest notch of ``response`` (k,) complex on ``freq_hz`` (k,) within [lo_hz, hi_hz]."""
    freq_hz = np.asarray(freq_hz, dtype=float)
    response = np.asarray(response)
    if freq_hz.shape != response.shape or freq_hz.ndim != 1:
        raise FrfInputError(f"freq_hz and response must be matching (k,) arrays, got {freq_hz.shape} and "
                            f"{response.shape}")
    band = np.flatnonzero((freq_hz >= lo_hz) & (freq_hz <= hi_hz) & np.isfinite(response))
    if band.size < 5:
        raise FrfInputError(f"fewer than 5 finite bins in [{lo_hz:g}, {hi_hz:g}] Hz: widen the band or "
                            "lower --min-coherence")
    magnitude = np.abs(response[band])
    if np.any(magnitude <= 0):
        raise FrfInputError("the response is exactly zero somewhere in the band: no excitation reached the output")
    log_mag = np.log(magnitude)
    minima = [i for i in range(1, band.size - 1) if log_mag[i] < log_mag[i - 1] and log_mag[i] <= log_mag[i + 1]]
    if not minima:
        raise FrfInputError(f"no local minimum of |H| in [{lo_hz:g}, {hi_hz:g}] Hz")
    bounds = [0] + minima + [band.size - 1]
    best = None
    for k, i in enumerate(minima):
        left = bounds[k] + int(np.argmax(log_mag[bounds[k]:i + 1]))
        right = i + int(np.argmax(log_mag[i:bounds[k + 2] + 1]))
        depth = 20 / np.log(10) * (min(log_mag[left], log_mag[right]) - log_mag[i])
        if best is None or depth > best[0]:
            best = (depth, i, left, right)
    depth, i, left, right = best
    freq = refined_extremum_hz(freq_hz[band], log_mag, i)
    phase = np.unwrap(np.angle(response[band]))
    swing = float(np.degrees(abs(phase[right] - phase[left])))
    coh = float(coherence[band[i]]) if coherence is not None else float("nan")
    return AntiResonance(freq, float(depth), (float(freq_hz[band[left]]), float(freq_hz[band[right]])), swing, coh,
                         bool(depth >= min_depth_db), float(min_depth_db))
