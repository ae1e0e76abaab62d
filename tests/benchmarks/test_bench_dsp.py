"""Per-sample cost of the dsp kernels, against the naive per-sample scipy way.

Not part of the pass/fail criteria: in the normal test run (``--benchmark-disable``)
each body executes once, so the code cannot rot. Timed run and report::

    pytest tests/benchmarks --benchmark-enable --benchmark-json=.benchmarks/dsp.json
    python tools/bench_report.py .benchmarks/dsp.json

Every benchmark records ``samples`` and ``channels`` so the report can quote
ns per sample per channel; ``kind`` is ``compiled`` (one compiled call over
>= 1e5 samples), ``naive`` (a Python loop calling scipy per sample with
``zi``, as a Python user would write it) or ``tiny`` (the compiled call on
1e-300-scale inputs, which would produce subnormals without flushing).
"""

import numpy as np
import pytest
import scipy.signal

from dsp import fir, fxlms, hysteresis, iir, ppf, selfsense

COMPILED_SAMPLES = 100_000
NAIVE_SAMPLES = 2_000
TINY = 1e-300


def record(benchmark, kernel, kind, samples, channels=1):
    benchmark.extra_info.update(kernel=kernel, kind=kind, samples=samples, channels=channels)


@pytest.fixture(scope="module")
def signal():
    return np.random.default_rng(0).standard_normal((COMPILED_SAMPLES, 4))


# --- FIR 201 taps -----------------------------------------------------------

TAPS = fir.design_bandpass()


@pytest.mark.parametrize("channels", [1, 4])
@pytest.mark.parametrize("kind", ["compiled", "tiny"])
def test_fir(benchmark, signal, channels, kind):
    x = np.ascontiguousarray(signal[:, :channels] * (TINY if kind == "tiny" else 1.0))
    record(benchmark, "fir201", kind, COMPILED_SAMPLES, channels)
    benchmark(fir.filter_samples, TAPS, x)


def test_fir_naive(benchmark, signal):
    x = signal[:NAIVE_SAMPLES, 0]

    def naive():
        zi = np.zeros(TAPS.size - 1)
        out = np.empty(x.size)
        for n in range(x.size):
            y, zi = scipy.signal.lfilter(TAPS, 1.0, x[n : n + 1], zi=zi)
            out[n] = y[0]
        return out

    record(benchmark, "fir201", "naive", NAIVE_SAMPLES)
    benchmark(naive)


# --- biquad (IIR high-pass, one section; PPF filter) -------------------------

HIGHPASS = iir.design_highpass(order=2)
PPF = ppf.design_ppf(120.0, 0.1, 2e5)


@pytest.mark.parametrize("kind", ["compiled", "tiny"])
def test_biquad(benchmark, signal, kind):
    x = np.ascontiguousarray(signal[:, :1] * (TINY if kind == "tiny" else 1.0))
    record(benchmark, "biquad", kind, COMPILED_SAMPLES)
    benchmark(iir.filter_samples, HIGHPASS, x)


def test_ppf(benchmark, signal):
    x = np.ascontiguousarray(signal[:, :1])
    record(benchmark, "ppf1", "compiled", COMPILED_SAMPLES)
    benchmark(ppf.filter_samples, PPF, x)


def test_biquad_naive(benchmark, signal):
    x = signal[:NAIVE_SAMPLES, 0]

    def naive():
        zi = np.zeros((HIGHPASS.shape[0], 2))
        out = np.empty(x.size)
        for n in range(x.size):
            y, zi = scipy.signal.sosfilt(HIGHPASS, x[n : n + 1], zi=zi)
            out[n] = y[0]
        return out

    record(benchmark, "biquad", "naive", NAIVE_SAMPLES)
    benchmark(naive)


# --- FxLMS 2x2 --------------------------------------------------------------

GRID_HZ = np.arange(50.0, 301.0, 5.0)
PATH = fxlms.SecondaryPathTable(
    GRID_HZ, (1e-6 * np.exp(-2j * np.pi * GRID_HZ / 400.0))[:, None, None] * np.array([[1.0, 0.3], [0.4, 1.0]])
)
FXLMS = fxlms.FxlmsParams(mu=0.002, gamma=1e-6, normalized=True)


def fxlms_inputs(samples, scale):
    freq = np.full(samples, 8000.0 / 60.0)
    angle = np.cumsum(2 * np.pi * freq / 10_000.0)
    error = scale * np.random.default_rng(1).standard_normal((samples, 2))
    return angle, freq, error


@pytest.mark.parametrize("kind", ["compiled", "tiny"])
def test_fxlms_2x2(benchmark, kind):
    angle, freq, error = fxlms_inputs(COMPILED_SAMPLES, TINY if kind == "tiny" else 1e-6)
    record(benchmark, "fxlms2x2", kind, COMPILED_SAMPLES)
    benchmark(lambda: fxlms.run_open_loop(FXLMS, PATH, angle, freq, error))


def test_fxlms_2x2_naive(benchmark):
    angle, freq, error = fxlms_inputs(NAIVE_SAMPLES, 1e-6)

    def naive():
        w = np.zeros((2, 2))
        out = np.empty((angle.size, 2))
        for k in range(angle.size):
            x = np.array([np.sin(angle[k]), np.cos(angle[k])])
            out[k] = w @ x
            s = np.array([[np.interp(freq[k], GRID_HZ, PATH.response[:, m, n].real)
                           + 1j * np.interp(freq[k], GRID_HZ, PATH.response[:, m, n].imag)
                           for n in range(2)] for m in range(2)])
            rotated = s * np.exp(1j * angle[k])
            gradient = np.einsum("mnk,n->mk", np.stack([rotated.imag, rotated.real], -1), error[k])
            step = FXLMS.mu / (FXLMS.regularization + np.sum(np.abs(s) ** 2, axis=1))
            w = (1 - FXLMS.gamma) * w - step[:, None] * gradient
        return out

    record(benchmark, "fxlms2x2", "naive", NAIVE_SAMPLES)
    benchmark(naive)


# --- self-sensing chain -----------------------------------------------------

TABLE = hysteresis.HysteresisTable(np.array([10.0, 50.0, 100.0]), np.array([1.9e-6, 2.0e-6, 2.1e-6]),
                                   np.array([0.03, 0.04, 0.05]))
CHAIN = selfsense.SelfSensingParams.design(TABLE, 0.07)
CHAIN_SHORT_FIR = selfsense.SelfSensingParams.design(TABLE, 0.07, order=4, pass_lo_hz=100.0,
                                                     pass_hi_hz=1000.0)


def chain_inputs(samples, scale):
    t = np.arange(samples) / 10_000.0
    voltage = scale * (500.0 + 60.0 * np.sin(2 * np.pi * 133.3 * t))
    current = scale * 0.1 * np.cos(2 * np.pi * 133.3 * t)
    return voltage, current


@pytest.mark.parametrize("kind", ["compiled", "tiny"])
def test_selfsense_chain(benchmark, kind):
    voltage, current = chain_inputs(COMPILED_SAMPLES, TINY if kind == "tiny" else 1.0)
    record(benchmark, "selfsense", kind, COMPILED_SAMPLES)
    benchmark(selfsense.reconstruct, voltage, current, CHAIN)


def test_selfsense_chain_without_its_fir(benchmark):
    """The chain with a 5-tap band-pass: what the chain costs beyond its three 203-tap products."""
    voltage, current = chain_inputs(COMPILED_SAMPLES, 1.0)
    record(benchmark, "selfsense_no_fir", "compiled", COMPILED_SAMPLES)
    benchmark(selfsense.reconstruct, voltage, current, CHAIN_SHORT_FIR)


def test_selfsense_chain_naive(benchmark):
    voltage, current = chain_inputs(NAIVE_SAMPLES, 1.0)
    taps_q, taps_u, taps_h = CHAIN.charge_taps, CHAIN.voltage_taps, CHAIN.quadrature_taps
    table = TABLE

    def naive():
        zq = np.zeros(taps_q.size - 1)
        zu = np.zeros(taps_u.size - 1)
        zh = np.zeros(taps_h.size - 1)
        charge = 0.0
        out = np.empty(voltage.size)
        for n in range(voltage.size):
            charge += 1e-4 * current[n]  # mean current per period, as CHAIN's default "average" sampling
            qf, zq = scipy.signal.lfilter(taps_q, 1.0, [charge], zi=zq)
            uf, zu = scipy.signal.lfilter(taps_u, 1.0, [voltage[n]], zi=zu)
            uh, zh = scipy.signal.lfilter(taps_h, 1.0, [voltage[n]], zi=zh)
            out[n] = 0.07 * (qf[0] - table.electrical_charge_c(uf[0], uh[0]))
        return out

    record(benchmark, "selfsense", "naive", NAIVE_SAMPLES)
    benchmark(naive)


# --- control: what subnormals cost without flushing ---------------------------


@pytest.mark.parametrize("kind", ["compiled", "tiny"])
def test_scipy_sosfilt_without_flushing(benchmark, signal, kind):
    """scipy's own sosfilt, which does not flush, on 1e-310 (subnormal) inputs: the penalty on this CPU."""
    bank = np.repeat(HIGHPASS, 8, axis=0)
    x = np.ascontiguousarray(signal[:, 0] * (1e-310 if kind == "tiny" else 1.0))
    record(benchmark, "scipy_sosfilt8_control", kind, COMPILED_SAMPLES)
    benchmark(scipy.signal.sosfilt, bank, x)
