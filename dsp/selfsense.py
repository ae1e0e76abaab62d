"""The self-sensing chain: actuator voltage and current -> stack displacement (thesis 4.3, eq. 4.11).

Per sample, for one actuator::

    q      = trapezoid integral of the current i             (C)
    q_f    = band-pass(q)                                    (C)
    u_f    = band-pass(u),  u_q = quadrature band-pass(u)    (V)
    q_elec = C'(A) (u_f + tan(delta(A)) u_q),  A = |u_f + j u_q|
    x      = gain_m_per_c * (q_f - q_elec)                   (m)

Integrate, then filter. Both are linear, so the order does not change the
steady response, but it changes what start-up and drift leave behind. The
band-pass taps sum exactly to zero and are symmetric (a double zero at DC),
so a current offset (a ramp in q) is removed exactly once the delay line is
full, and the unknown integration constant disappears with it. Filtering
first and integrating afterwards would keep the start-up transient of the
filter as a permanent charge offset.

How the current is integrated depends on what the DAQ's current sample
means (``current_sampling``):

- ``"average"`` (default): the sample is the mean current over the last
  sample period, as an integrating or sigma-delta converter delivers it and
  as the HIL plant models it. Then ``q[k] = q[k-1] + T i[k]`` is exact.
- ``"instantaneous"``: the sample is the current at the sampling instant.
  The trapezoid rule is then exact in phase but reads (wT/2)/tan(wT/2) low in
  amplitude (0.3 % at 300 Hz, 10 kHz), while the electrical charge computed
  from the voltage has no such error, so the difference would leak
  electrical charge into the displacement. The charge path therefore carries
  the 3-tap correction [-1/12, 7/6, -1/12] (residual < 2e-5 up to 300 Hz)
  folded into its taps.

Either way all three FIRs have order + 3 taps and the delay order/2 + 1
samples (the voltage taps, and the charge taps without correction, are
padded by one zero at each end). The whole chain then passes the true
displacement through the response :func:`chain_response` (the band-pass and
that delay), which the diagnosis compensates.

Quadrature: the loss term needs the voltage 90 deg behind. A Hilbert FIR
with the band-pass's own length and delay (``dsp.fir.quadrature_taps``)
gives it for any waveform in the band with no extra delay and no knowledge of
the frequency. The alternative, the derivative scaled by the rotation
frequency, is exact for a pure 1X tone but wrong by the ratio f / f_rot for
every other component (PPF action, excitation chirps, 2X). The price is the
quadrature's gain error against the band-pass (within 1.3 % over 100-300 Hz,
3.9 % down to 50 Hz), which enters only the small loss term: for tan(delta)
= 0.04 it is at most 1.6e-3 of the electrical charge.
"""

from collections import namedtuple
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from dsp import fir
from dsp._checks import finite_number, positive_number, real_array, require
from dsp._numerics import accumulate, flush, take_output
from dsp.hysteresis import HysteresisTable, electrical_charge_of

TRAPEZOID_CORRECTION = np.array([-1.0 / 12.0, 7.0 / 6.0, -1.0 / 12.0])
CURRENT_SAMPLING = ("average", "instantaneous")
# The kernel's scalar vector (SelfSensingParams.kernel_args()[4]), one position per name.
SCALARS = ("gain_m_per_c", "period_s", "weight_now", "weight_previous")
GAIN_M_PER_C, PERIOD_S, WEIGHT_NOW, WEIGHT_PREVIOUS = range(len(SCALARS))
OUT_DISPLACEMENT_M = 0
OUT_MECHANICAL_CHARGE_C = 1
OUT_FILTERED_VOLTAGE_V = 2
OUT_VOLTAGE_AMPLITUDE_V = 3
OUT_SIZE = 4


@dataclass(frozen=True)
class SelfSensingParams:
    """Parameters of one actuator's reconstruction.

    ``bandpass_taps``: symmetric, odd-length FIR (``dsp.fir.design_bandpass``);
    ``hysteresis``: the electrical model; ``gain_m_per_c``: the scalar f1^-1
    from mechanical charge to displacement (m/C, non-zero); ``rate_hz``: the
    sample rate; ``current_sampling``: "average" or "instantaneous" (module
    docstring). Derived kernel taps are computed once, here.
    """

    bandpass_taps: np.ndarray
    hysteresis: HysteresisTable
    gain_m_per_c: float
    rate_hz: float = 10_000.0
    current_sampling: str = "average"
    charge_taps: np.ndarray = field(init=False, repr=False)
    voltage_taps: np.ndarray = field(init=False, repr=False)
    quadrature_taps: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        taps = real_array(self.bandpass_taps, "bandpass_taps", ndim=1, min_length=5)
        require(isinstance(self.hysteresis, HysteresisTable), "hysteresis must be a HysteresisTable")
        gain = finite_number(self.gain_m_per_c, "gain_m_per_c")
        require(gain != 0.0, "gain_m_per_c must be non-zero")
        positive_number(self.rate_hz, "rate_hz")
        require(
            self.current_sampling in CURRENT_SAMPLING,
            f"current_sampling must be one of {CURRENT_SAMPLING}, got {self.current_sampling!r}",
        )
        quadrature = fir.quadrature_taps(taps)  # also checks odd length and symmetry
        instantaneous = self.current_sampling == "instantaneous"
        derived = {
            "bandpass_taps": taps,
            "charge_taps": np.convolve(taps, TRAPEZOID_CORRECTION) if instantaneous else np.pad(taps, 1),
            "voltage_taps": np.pad(taps, 1),
            "quadrature_taps": np.pad(quadrature, 1),
        }
        for name, value in derived.items():
            value = np.ascontiguousarray(value)
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @classmethod
    def design(cls, hysteresis, gain_m_per_c, rate_hz=10_000, order=200, pass_lo_hz=40.0,
               pass_hi_hz=1000.0, method="equiripple", current_sampling="average"):
        """Parameters with a band-pass designed by :func:`dsp.fir.design_bandpass`."""
        taps = fir.design_bandpass(rate_hz, order, pass_lo_hz, pass_hi_hz, method)
        return cls(taps, hysteresis, gain_m_per_c, rate_hz, current_sampling)

    def _scalars(self):
        """(4,) in the order of :data:`SCALARS`: [gain_m_per_c, period_s, weight of this current sample,
        weight of the previous one]."""
        period = 1.0 / float(self.rate_hz)
        if self.current_sampling == "instantaneous":
            return np.array([float(self.gain_m_per_c), period, 0.5, 0.5])  # trapezoid
        return np.array([float(self.gain_m_per_c), period, 1.0, 0.0])  # mean current: exact sum

    @property
    def delay_samples(self):
        """Whole-sample delay of the chain, order/2 + 1."""
        return (self.charge_taps.shape[0] - 1) // 2

    def kernel_args(self):
        """(charge_taps, voltage_taps, quadrature_taps, table (3, k), scalars (4,)): the chain's parameters,
        which :func:`make_bank` stacks, one row per actuator, in :func:`bank_run`'s argument order."""
        return (
            self.charge_taps,
            self.voltage_taps,
            self.quadrature_taps,
            self.hysteresis.kernel_table(),
            self._scalars(),
        )


def chain_response(params, freq_hz):
    """Complex response from true displacement to reconstructed displacement at ``freq_hz``.

    The padded band-pass, i.e. its amplitude and a delay of ``delay_samples``;
    the trapezoid rule and its correction are folded in to within 2e-5.
    """
    return fir.response(params.voltage_taps, freq_hz, params.rate_hz)


SelfSensingBank = namedtuple("SelfSensingBank", "charge_taps voltage_taps quadrature_taps tables scalars partial "
                                                "cursors integrators")
SelfSensingBank.__doc__ = """Every actuator's chain, stacked on axis 0, in :func:`bank_run`'s argument order.

Parameters: ``charge_taps``, ``voltage_taps``, ``quadrature_taps`` (a, L), or (1, L) when every chain
has the same filters (then shared: one copy in the cache instead of a), ``tables`` (a, 3, rows)
(:meth:`dsp.hysteresis.HysteresisTable.kernel_table` each), ``scalars`` (a, 4) (:data:`SCALARS`).
State: ``partial`` (3a, L) the FIRs' partial sums in transposed form (``dsp._numerics``), rows
3a, 3a + 1, 3a + 2 the charge, voltage and quadrature of actuator a; ``cursors`` (a,) int64 each
actuator's position in [0, L); ``integrators`` (a, 2): [charge_c, previous current_a]."""


def make_bank(chains):
    """A :class:`SelfSensingBank` at rest for a sequence of :class:`SelfSensingParams` (one per actuator).

    The chains must share their FIR length and their hysteresis table's row count (ValueError otherwise).
    """
    chains = list(chains)
    require(len(chains) >= 1, "make_bank needs at least one SelfSensingParams")
    require(all(isinstance(c, SelfSensingParams) for c in chains), "chains must be SelfSensingParams")
    args = [c.kernel_args() for c in chains]
    for k, name in enumerate(("charge_taps", "voltage_taps", "quadrature_taps", "table", "scalars")):
        shapes = {a[k].shape for a in args}
        require(len(shapes) == 1, f"the chains of one bank must share the shape of their {name}, got {sorted(shapes)}")
    stacked = [np.ascontiguousarray(np.stack([a[k] for a in args])) for k in range(5)]
    n, length = stacked[0].shape
    if all(np.array_equal(taps, taps[:1].repeat(n, axis=0)) for taps in stacked[:3]):
        stacked[:3] = [np.ascontiguousarray(taps[:1]) for taps in stacked[:3]]  # shared: a third of the cache
    return SelfSensingBank(*stacked, partial=np.zeros((3 * n, length)), cursors=np.zeros(n, dtype=np.int64),
                           integrators=np.zeros((n, 2)))


def reset(bank):
    """Clear a bank's state in place (the chains start from rest)."""
    bank.partial[:] = 0.0
    bank.cursors[:] = 0
    bank.integrators[:] = 0.0


@njit(cache=True, nogil=True)
def bank_run(charge_taps, voltage_taps, quadrature_taps, tables, scalars, partial, cursors, integrators,
             voltage_v, current_a, out):
    """Every actuator's chain over the rows of voltage_v (n, a) V and current_a (n, a) A, into out (n, a, OUT_SIZE).

    The bank's arrays as in :class:`SelfSensingBank`. Per row and actuator:
    [displacement_m, mechanical charge_c, filtered voltage_v, voltage amplitude_v] (columns
    ``OUT_*``); the filtered voltage shares the displacement's delay, so voltage and
    displacement phasors have one time reference. The loop calls it once a tick with one row
    (n = 1), a plain call on borrowed arrays (dsp.borrow): with owned ones a call counts a
    reference for each of its eleven arrays each way, and an inlined one (numba's
    ``inline="always"``) one more for each array taken out of the bank's tuple.
    """
    length = charge_taps.shape[1]
    for sample in range(voltage_v.shape[0]):
        for a in range(voltage_v.shape[1]):
            current = current_a[sample, a]
            charge = integrators[a, 0] + scalars[a, PERIOD_S] * (scalars[a, WEIGHT_NOW] * current
                                                                 + scalars[a, WEIGHT_PREVIOUS] * integrators[a, 1])
            integrators[a, 0] = charge
            integrators[a, 1] = current
            voltage = flush(voltage_v[sample, a])
            position = cursors[a]
            row = 3 * a
            taps = a if charge_taps.shape[0] > 1 else 0  # one set shared by every chain (make_bank)
            accumulate(charge_taps, taps, partial, row, position, flush(charge))
            accumulate(voltage_taps, taps, partial, row + 1, position, voltage)
            accumulate(quadrature_taps, taps, partial, row + 2, position, voltage)
            charge_f = take_output(partial, row, position)
            voltage_f = take_output(partial, row + 1, position)
            voltage_q = take_output(partial, row + 2, position)
            cursors[a] = position + 1 if position + 1 < length else 0
            mechanical = charge_f - electrical_charge_of(tables, a, voltage_f, voltage_q)
            out[sample, a, OUT_DISPLACEMENT_M] = scalars[a, GAIN_M_PER_C] * mechanical
            out[sample, a, OUT_MECHANICAL_CHARGE_C] = mechanical
            out[sample, a, OUT_FILTERED_VOLTAGE_V] = voltage_f
            out[sample, a, OUT_VOLTAGE_AMPLITUDE_V] = np.sqrt(voltage_f * voltage_f + voltage_q * voltage_q)


def reconstruct_all(voltage_v, current_a, params, state=None):
    """The chain over arrays (n,); returns (n, 4) rows as in :func:`bank_run`.

    ``state``: a one-actuator :class:`SelfSensingBank` (``make_bank([params])``) to process a
    stream in chunks; it must have been made for ``params``.
    """
    voltage = real_array(voltage_v, "voltage_v", ndim=1, finite=False)
    current = real_array(current_a, "current_a", ndim=1, finite=False)
    require(
        voltage.shape == current.shape,
        f"voltage_v and current_a must have the same shape, got {voltage.shape} and {current.shape}",
    )
    require(isinstance(params, SelfSensingParams), "params must be a SelfSensingParams")
    if state is None:
        state = make_bank([params])
    require(isinstance(state, SelfSensingBank) and state.cursors.shape[0] == 1,
            "state must be a one-actuator SelfSensingBank (make_bank([params]))")
    require(
        state.partial.shape == (3, params.charge_taps.shape[0])
        and all(np.array_equal(mine[0], theirs) for mine, theirs in zip(state[:5], params.kernel_args())),
        "state was made for other params (make_bank([params]))",
    )
    require(state.cursors.shape == (1,) and 0 <= int(state.cursors[0]) < params.charge_taps.shape[0]
            and state.integrators.shape == (1, 2), "state is not a one-chain bank at a valid position")
    out = np.empty((voltage.shape[0], 1, OUT_SIZE))
    bank_run(*state, voltage[:, None], current[:, None], out)
    return out[:, 0, :]


def reconstruct(voltage_v, current_a, params, state=None):
    """Displacement (m), shape (n,), from actuator voltage (V) and current (A), shapes (n,).

    The first ``len(params.charge_taps)`` samples are the filters' start-up.
    Pass a state from ``make_bank([params])`` to process a stream in chunks.
    """
    return reconstruct_all(voltage_v, current_a, params, state)[:, OUT_DISPLACEMENT_M]
