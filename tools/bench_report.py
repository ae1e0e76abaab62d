"""Turn a pytest-benchmark JSON of tests/benchmarks into the kernel table of BENCHMARKS.md.

Usage:

    pytest tests/benchmarks --benchmark-enable --benchmark-json=.benchmarks/dsp.json
    python tools/bench_report.py .benchmarks/dsp.json [--write BENCHMARKS.md]

Quotes medians (this machine is shared and noisy) as ns per sample per
channel, the ratio to the naive per-sample scipy loop measured in the same
run, and the ratio of 1e-300-scale inputs to normal ones.
"""

import argparse
import json
import platform
import sys
from pathlib import Path

from rt.markdown import write_section

TARGETS_NS = {"fir201": 150.0, "biquad": 10.0, "ppf1": 10.0, "fxlms2x2": 100.0, "selfsense_no_fir": 30.0,
              "plant_ims_18modes": 3000.0, "full_tick_sim": 5000.0}
LABELS = {
    "fir201": "FIR band-pass, 201 taps",
    "biquad": "biquad (IIR high-pass, 1 section)",
    "ppf1": "PPF, 1 filter (biquad)",
    "fxlms2x2": "FxLMS 2x2, LUT 51 points",
    "selfsense": "self-sensing chain, full (3 x 203-tap FIR)",
    "selfsense_no_fir": "self-sensing chain excluding its FIR (5-tap filter)",
    "scipy_sosfilt8_control": "control: scipy.signal.sosfilt, 8 sections, no flushing, 1e-310 inputs",
    "plant_ims_18modes": "HIL plant step, IMS preset, 18 modes, 20 channels, noise on",
    "full_tick_sim": "full loop tick: 4x self-sensing + PPF + FxLMS 2x2 + safety + plant (mean)",
}
BEGIN, END = "<!-- dsp-benchmarks:begin -->", "<!-- dsp-benchmarks:end -->"


def per_sample_ns(entry):
    info = entry["extra_info"]
    return entry["stats"]["median"] / (info["samples"] * info["channels"]) * 1e9


def table(data):
    rows = {}
    for entry in data["benchmarks"]:
        info = entry["extra_info"]
        rows[(info["kernel"], info["kind"], info["channels"])] = per_sample_ns(entry)
    lines = [
        "| kernel | channels | compiled ns/sample/ch (median) | target | naive scipy per-sample ns | naive / compiled | 1e-300 inputs / normal |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for (kernel, kind, channels), value in sorted(rows.items()):
        if kind != "compiled":
            continue
        naive = rows.get((kernel, "naive", 1))
        tiny = rows.get((kernel, "tiny", channels))
        target = TARGETS_NS.get(kernel)
        lines.append(
            f"| {LABELS.get(kernel, kernel)} | {channels} | {value:.1f} | "
            f"{'<= %g' % target if target else '-'} | {f'{naive:,.0f}' if naive else '-'} | "
            f"{f'{naive / value:,.0f}x' if naive else '-'} | {f'{tiny / value:.2f}' if tiny else '-'} |"
        )
    return "\n".join(lines)


def machine(data):
    info = data.get("machine_info", {})
    cpu = info.get("cpu", {})
    return (
        f"{cpu.get('brand_raw', platform.processor() or 'unknown CPU')}, "
        f"{cpu.get('count', '?')} logical cores, {info.get('system', platform.system())} "
        f"{info.get('release', platform.release())}, Python {info.get('python_version', platform.python_version())}"
    )


def section(data, command):
    return "\n".join([
        f"Measured {data.get('datetime', '')[:19].replace('T', ' ')} UTC on: {machine(data)}.",
        "",
        f"Command: `{command}`",
        "",
        table(data),
    ])


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python tools/bench_report.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 printed (and written); 1 the JSON cannot be read; 2 bad flags.")
    parser.add_argument("json", type=Path, help="pytest-benchmark JSON file")
    parser.add_argument("--write", type=Path, help="replace the dsp section of this markdown file")
    parser.add_argument(
        "--command",
        default="pytest tests/benchmarks --benchmark-enable --benchmark-json=.benchmarks/dsp.json "
        "&& python tools/bench_report.py .benchmarks/dsp.json --write BENCHMARKS.md",
    )
    args = parser.parse_args(argv)
    try:
        data = json.loads(args.json.read_text())
    except (OSError, json.JSONDecodeError) as error:
        sys.exit(f"bench_report: cannot read {args.json}: {error}")
    text = section(data, args.command)
    if args.write is None:
        print(text)
        return
    write_section(args.write, BEGIN, END, text, "Compiled kernels (dsp/ and the HIL plant)")
    print(f"wrote {args.write}")


if __name__ == "__main__":
    main()
