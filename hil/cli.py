"""``rt-model``: natural frequencies, Campbell diagram and FRFs of a rotor spec.

Examples::

    rt-model ims_testbench                         # shipped preset, 0/5000/10000 rpm
    rt-model my_rotor.toml --speeds-rpm 0,3000,6000 --json
    rt-model ims_testbench --campbell campbell.png --max-rpm 17700
    rt-model ims_testbench --frf voltage:2H strain_2H --png frf.png --speed-rpm 0
    rt-model ims_testbench --write-spec my_rig.toml                      # a rig description to edit
    rt-model ims_testbench --scale stack_stiffness=1.15 --write-spec stiffer.toml

Exits 0 on success, 2 with a one-line reason on bad input.
"""

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from hil.outputs import OutputError, check_plot_output
from hil.presets import resolve_spec
from hil.rotor import RotorModel
from hil.config import dump_toml
from hil.spec import SpecError, entry_origin, parse_spec, read_document_origins, read_spec
from hil.spec_parameters import PARAMETERS, SpecParameterError, scale_spec_document
from dsp.pipes import quiet_on_closed_pipe


def _speeds(text):
    try:
        speeds = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--speeds-rpm must be comma-separated numbers, got {text!r}") from None
    if not speeds or any(not np.isfinite(s) or s < 0 for s in speeds):
        raise argparse.ArgumentTypeError(f"--speeds-rpm must be finite speeds >= 0, got {text!r}")
    return speeds


def parser():
    p = argparse.ArgumentParser(
        prog="rt-model",
        description="Natural frequencies, Campbell diagram and FRFs of a rotor spec (TOML file or shipped preset name).",
        epilog="Exit status: 0 done, 2 bad input (one line). Inputs for --frf: voltage:ACTUATOR (an actuator name of "
        "the spec), force:NODE:y|z (the shaft's), force:BODY:NODE:y|z (another body's), unbalance:PLANE (run-up "
        "response per g mm). Outputs: a sensor name of the spec, node:NODE:y|z, node:BODY:NODE:y|z, stack:ACTUATOR "
        "(its elongation).",
    )
    p.add_argument("spec", help="rotor spec file (.toml) or preset name, e.g. ims_testbench")
    p.add_argument("--speeds-rpm", type=_speeds, default=[0.0, 5000.0, 10000.0],
                   help="comma-separated speeds for the natural frequencies (default 0,5000,10000)")
    p.add_argument("--modes", type=int, default=8, help="how many modes to list per speed (default 8)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--campbell", type=Path, metavar="PNG", help="draw the Campbell diagram with the run-up line")
    p.add_argument("--max-rpm", type=float, help="top speed of the Campbell diagram (default: the top of the "
                                                  "spec's speed range, [limits].speed_max_rpm within its [adc] "
                                                  "speed coding: 17700 for the IMS preset)")
    p.add_argument("--critical-speeds", action="store_true",
                   help="also list the critical speeds (1X crossing the lowest --modes frequencies) in the spec's "
                        "speed range ([limits], within its [adc] coding), from a Campbell grid of 61 speeds")
    p.add_argument("--frf", nargs=2, metavar=("IN", "OUT"), help="compute the FRF from IN to OUT")
    p.add_argument("--freq-hz", default="5:400:0.5", help="FRF grid START:STOP:STEP in Hz (default 5:400:0.5)")
    p.add_argument("--speed-rpm", type=float, default=0.0, help="rotor speed for the FRF (default 0)")
    p.add_argument("--png", type=Path, help="with --frf: draw magnitude and phase to this PNG")
    p.add_argument("--scale", action="append", default=[], metavar="PARAM=FACTOR",
                   help="scale a parameter group of the spec before anything else (repeatable; parameters: "
                        + ", ".join(PARAMETERS) + "); e.g. --scale stack_stiffness=1.15")
    p.add_argument("--write-spec", type=Path, metavar="OUT.toml",
                   help="write the spec (scaled, with --scale) as TOML: a rig description to edit, or the "
                        "perturbed start of an rt-identify update study; an existing file is not replaced")
    return p


def _factors(scales):
    """{parameter: factor} of the --scale PARAM=FACTOR options."""
    factors = {}
    for text in scales:
        name, _, value = text.partition("=")
        try:
            factor = float(value)
        except ValueError:
            raise SpecError(f"--scale must be PARAM=FACTOR, got {text!r}") from None
        if not math.isfinite(factor) or factor <= 0:
            raise SpecError(f"--scale {name}: the factor must be a finite number > 0, got {value}")
        if name in factors:
            raise SpecError(f"--scale {name} given twice")
        factors[name] = factor
    return factors


def _load(name, factors=None, write_to=None):
    """The RotorModel of spec ``name`` with ``factors`` applied; with ``write_to``, that spec written as TOML."""
    try:
        path = resolve_spec(name)
    except FileNotFoundError as error:
        raise SpecError(str(error).strip('"')) from None
    if not factors and write_to is None:
        return RotorModel(read_spec(path))
    document, origins = read_document_origins(path)  # its include resolved: --write-spec writes the whole description
    try:
        document = scale_spec_document(document, factors or {})
    except SpecParameterError as error:
        raise SpecError(f"--scale {error}") from None
    scaled = ", ".join(f"{n} x{f:g}" for n, f in (factors or {}).items())
    try:
        spec = parse_spec(document, f"{path}" + (f" ({scaled})" if scaled else ""))
    except SpecError as error:
        raise SpecError(f"{path}: {error}{entry_origin(str(error), origins, path)}") from None
    if write_to is not None:
        header = f"written by rt-model from {path}" + (f", scaled: {scaled}" if scaled else "")
        try:
            with open(write_to, "x") as handle:
                handle.write(dump_toml(document, header) + "\n")
        except FileExistsError:
            raise SpecError(f"--write-spec {write_to} exists; remove it or give another name") from None
        except OSError as error:
            raise SpecError(f"--write-spec {write_to}: {error.strerror}") from None
    return RotorModel(spec)


def _grid(text):
    try:
        start, stop, step = (float(v) for v in text.split(":"))
    except ValueError:
        raise SpecError(f"--freq-hz must be START:STOP:STEP, got {text!r}") from None
    if not (0 <= start < stop and step > 0 and (stop - start) / step <= 200_000):
        raise SpecError(f"--freq-hz {text!r}: need 0 <= START < STOP, STEP > 0, at most 200000 points")
    return np.arange(start, stop + step / 2, step)


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise SpecError("plots need matplotlib: pip install 'rotorsense[plot]'") from None
    return plt


def campbell_png(rotor, path, max_rpm, count=6):
    plt = _pyplot()

    def progress(done, total):
        if rotor.is_large and (done % 6 == 0 or done == total):
            print(f"  {done}/{total} speeds", file=sys.stderr, flush=True)
    speeds, freqs, whirls = rotor.campbell(np.linspace(0.0, max_rpm, 36), count, progress)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    labelled = set()
    for j in range(freqs.shape[1]):
        for whirl, style in (("forward", "-"), ("backward", "--")):
            mask = whirls[:, j] == whirl
            label = f"mode pair {j // 2 + 1}, {whirl} whirl"
            ax.plot(speeds, np.where(mask, freqs[:, j], np.nan), style, color=f"C{j // 2}",
                    label=label if mask.any() and label not in labelled else None)
            if mask.any():
                labelled.add(label)
    ax.plot(speeds, speeds / 60.0, "k:", label="run-up (1X)")
    ax.set_xlabel("rotational speed (rpm)")
    ax.set_ylabel("natural frequency (Hz)")
    ax.set_title(f"Campbell diagram: {rotor.spec.name}")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def frf_png(freq, response, title, path):
    plt = _pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    top.semilogy(freq, np.abs(response))
    top.set_ylabel("magnitude")
    top.set_title(title)
    bottom.plot(freq, np.degrees(np.unwrap(np.angle(response))))
    bottom.set_ylabel("phase (deg)")
    bottom.set_xlabel("frequency (Hz)")
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run(args, out):
    if args.png and not args.frf:
        raise SpecError("--png needs --frf IN OUT")
    for flag, path in (("--campbell", args.campbell), ("--png", args.png)):
        if path:  # before any work: a drawing that cannot be saved would be lost after it
            try:
                check_plot_output(path, flag)
            except OutputError as error:
                raise SpecError(str(error)) from None
    if args.modes < 1:  # before --write-spec writes anything
        raise SpecError(f"--modes must be >= 1, got {args.modes}")
    if args.max_rpm is not None and not (math.isfinite(args.max_rpm) and args.max_rpm > 0):
        raise SpecError(f"--max-rpm must be a finite speed > 0, got {args.max_rpm:g}")
    rotor = _load(args.spec, _factors(args.scale), args.write_spec)
    table = []
    for index, speed in enumerate(args.speeds_rpm):
        if rotor.is_large:  # seconds per speed: say what is being solved
            print(f"solving the lowest {args.modes} modes of {rotor.n_dof} DOF at {speed:g} rpm (sparse, "
                  f"{index + 1}/{len(args.speeds_rpm)}) ...", file=sys.stderr, flush=True)
        table.append(rotor.natural_frequencies_hz(speed, args.modes))
    result = {"spec": rotor.spec.name, "speeds_rpm": args.speeds_rpm,
              "natural_frequencies_hz": [[round(float(f), 4) for f in row] for row in table]}
    if args.critical_speeds:
        low, high = rotor.spec.limits.speed_range_rpm(rotor.spec.adc)
        low = max(low, 0.0)
        print(f"finding the critical speeds in {low:g}..{high:g} rpm (61 speeds) ...", file=sys.stderr, flush=True)
        found = rotor.critical_speeds(np.linspace(low, high, 61), args.modes)
        result["speed_range_rpm"] = [low, high]
        result["critical_speeds"] = [{"speed_rpm": round(s, 1), "frequency_hz": round(f, 3), "whirl": w}
                                     for s, f, w in found]
    if args.campbell:
        max_rpm = args.max_rpm or rotor.spec.limits.speed_range_rpm(rotor.spec.adc)[1]
        print(f"drawing Campbell diagram up to {max_rpm:g} rpm ...", file=sys.stderr, flush=True)
        campbell_png(rotor, args.campbell, max_rpm)
        result["campbell_png"] = str(args.campbell)
    if args.frf:
        freq = _grid(args.freq_hz)
        try:
            response = rotor.frf(args.frf[0], args.frf[1], freq, args.speed_rpm)
        except ValueError as error:
            raise SpecError(str(error)) from None
        result["frf"] = {"input": args.frf[0], "output": args.frf[1], "speed_rpm": args.speed_rpm,
                         "freq_hz": freq.tolist(), "real": response.real.tolist(), "imag": response.imag.tolist()}
        if args.png:
            frf_png(freq, response, f"{args.frf[0]} -> {args.frf[1]} at {args.speed_rpm:g} rpm", args.png)
            result["frf"]["png"] = str(args.png)
    if args.json:
        json.dump(result, out)
        out.write("\n")
        return
    if args.write_spec:
        out.write(f"wrote {args.write_spec}" + (f" ({', '.join(args.scale)})" if args.scale else "") + "\n")
    out.write(f"{rotor.spec.name}: {rotor.shaft_nodes} nodes, {rotor.n_dof} DOF, "
              f"rotor mass {rotor.total_mass_kg():.2f} kg\n")
    out.write("damped natural frequencies (Hz)\n")
    for speed, row in zip(args.speeds_rpm, table):
        out.write(f"{speed:8.0f} rpm: " + "  ".join(f"{f:8.2f}" for f in row) + "\n")
    if args.critical_speeds:
        low, high = result["speed_range_rpm"]
        out.write(f"critical speeds in {low:g}..{high:g} rpm (1X crossing the lowest {args.modes} frequencies)\n")
        for entry in result["critical_speeds"]:
            out.write(f"  {entry['speed_rpm']:8.0f} rpm  {entry['frequency_hz']:8.2f} Hz  {entry['whirl']}\n")
        if not result["critical_speeds"]:
            out.write("  none\n")
    for key in ("campbell_png",):
        if key in result:
            out.write(f"wrote {result[key]}\n")
    if args.frf:
        magnitude = np.abs(response)
        out.write(f"FRF {args.frf[0]} -> {args.frf[1]}: peak {magnitude.max():.4g} at {freq[magnitude.argmax()]:g} Hz, "
                  f"minimum {magnitude.min():.4g} at {freq[magnitude.argmin()]:g} Hz\n")
        if args.png:
            out.write(f"wrote {args.png}\n")


@quiet_on_closed_pipe
def main(argv=None):
    args = parser().parse_args(argv)
    try:
        run(args, sys.stdout)
    except SpecError as error:
        print(f"rt-model: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
