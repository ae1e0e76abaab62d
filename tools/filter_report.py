"""Print the filter trade-off tables of docs/filters.md from the designs in dsp/.

Usage: `python tools/filter_report.py` (markdown to stdout). Every number in
docs/filters.md comes from this script; rerun it after changing a design.
"""

import argparse
import numpy as np

from dsp import fir, iir

RATE_HZ = 10_000.0
FREQS_HZ = [1.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 300.0, 1000.0, 2000.0]
BAND_HZ = np.linspace(100.0, 300.0, 401)
WIDE_BAND_HZ = np.linspace(50.0, 300.0, 501)


def magnitude_rows():
    lines = [
        "| design | " + " | ".join(f"{f:g} Hz" for f in FREQS_HZ) + " | max dev. 100-300 Hz | delay |",
        "| --- |" + " --- |" * (len(FREQS_HZ) + 2),
    ]
    for method in fir.METHODS:
        spec = fir.BandpassSpec(method=method)
        taps = spec.design()
        mag = np.abs(fir.response(taps, FREQS_HZ, RATE_HZ))
        flat = np.max(np.abs(np.abs(fir.response(taps, BAND_HZ, RATE_HZ)) - 1.0))
        lines.append(
            f"| FIR {method}, order 200, 40-1000 Hz | " + " | ".join(f"{m:.3g}" for m in mag)
            + f" | {100 * flat:.2f} % | {1e3 * spec.group_delay_s:g} ms |"
        )
    for order in (1, 2, 4):
        sos = iir.design_highpass(corner_hz=40.0, order=order)
        mag = np.abs(iir.response(sos, FREQS_HZ, RATE_HZ))
        flat = np.max(np.abs(np.abs(iir.response(sos, BAND_HZ, RATE_HZ)) - 1.0))
        lines.append(
            f"| IIR Butterworth high-pass order {order}, 40 Hz | " + " | ".join(f"{m:.3g}" for m in mag)
            + f" | {100 * flat:.2f} % | see phase |"
        )
    return "\n".join(lines)


def phase_rows():
    freqs = [50.0, 100.0, 133.3, 200.0, 300.0]
    lines = [
        "| path | " + " | ".join(f"{f:g} Hz" for f in freqs) + " |",
        "| --- |" + " --- |" * len(freqs),
    ]
    fir_phase = -360.0 * np.array(freqs) * fir.BandpassSpec().group_delay_s
    lines.append("| FIR order 200 (linear phase, unwrapped, deg) | " + " | ".join(f"{p:.0f}" for p in fir_phase) + " |")
    for order in (1, 2, 4):
        h = iir.response(iir.design_highpass(corner_hz=40.0, order=order), freqs, RATE_HZ)
        lines.append(
            f"| IIR Butterworth order {order} (deg, lead) | " + " | ".join(f"{np.degrees(np.angle(v)):+.1f}" for v in h) + " |"
        )
        sos = iir.design_highpass(corner_hz=40.0, order=order)
        step_hz = 0.01
        above = np.angle(iir.response(sos, np.array(freqs) + step_hz, RATE_HZ))
        below = np.angle(iir.response(sos, np.array(freqs) - step_hz, RATE_HZ))
        delay_ms = -np.angle(np.exp(1j * (above - below))) / (2 * np.pi * 2 * step_hz) * 1e3
        lines.append(
            f"| IIR order {order} group delay (ms) | " + " | ".join(f"{d:+.2f}" for d in delay_ms) + " |"
        )
    return "\n".join(lines)


def quadrature_rows():
    lines = ["| band-pass design | quadrature gain error 100-300 Hz | 50-300 Hz | phase error |", "| --- | --- | --- | --- |"]
    for method in fir.METHODS:
        taps = fir.design_bandpass(method=method)
        quad = fir.quadrature_taps(taps)
        errors = []
        for band in (BAND_HZ, WIDE_BAND_HZ):
            ratio = fir.response(quad, band, RATE_HZ) / fir.response(taps, band, RATE_HZ)
            errors.append(np.max(np.abs(np.abs(ratio) - 1.0)))
        phase = np.max(np.abs(np.angle(ratio, deg=True) + 90.0))
        lines.append(f"| {method} | {100 * errors[0]:.2f} % | {100 * errors[1]:.2f} % | {phase:.1e} deg |")
    return "\n".join(lines)


def main():
    print("### Magnitude |H(f)|\n")
    print(magnitude_rows())
    print("\n### Phase in the control band\n")
    print(phase_rows())
    print("\n### Quadrature (Hilbert) FIR against its band-pass\n")
    print(quadrature_rows())


def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog="python tools/filter_report.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 printed.")
    return parser.parse_args(argv)


if __name__ == "__main__":
    parse_args()
    main()
