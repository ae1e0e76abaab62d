"""``rt-diag``: unbalance magnitude, phase and location from two rt-loop recordings.

    rt-diag CASE.h5 --reference REF.h5 [--method ls|wls] [--candidates planes|nodes]
            [--sensors NAMES|KINDS] [--closed-loop [--voltages measured|command] [--sampling held|ideal]
            [--stack-force voltage|charge]]
            [--two-unbalances] [--model SPEC] [--json]
            [--plot residual.png]

Both recordings should visit the same stationary speeds (``rt-loop --steps-rpm
...``), the reference without the test unbalance, as in the thesis. From each,
1X phasors over whole revolutions of the channels --sensors names (by default
the virtual displacement, compensated for the self-sensing filter), binned by speed; the
differences case - reference at the common speeds enter the estimation at
every candidate; the smallest relative residual is the location. The model
is the rotor spec the case recording kept (what its file said when it was
recorded, whatever the file says now), or --model's. Exit 0, or 2 with a
one-line reason.
"""

import argparse
import json
import sys


from diag.api import diagnose, given_model
from diag.recording import DiagnosisInputError
from hil.config import DAQ_SAMPLINGS
from hil.stack_stroke import STACK_FORCES
from diag.separation import location_words, separation_line
from hil.outputs import check_plot_output
from dsp.pipes import quiet_on_closed_pipe


def plot(result, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = [c["position_m"] for c in result["candidates"]]
    r = [c["relative_residual"] for c in result["candidates"]]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(x, r, "o-")
    for c in result["candidates"]:
        if not c["name"].startswith("node:"):
            ax.annotate(c["name"], (c["position_m"], c["relative_residual"]), textcoords="offset points", xytext=(0, 6),
                        ha="center", fontsize=8)
    ax.set_xlabel("axial position (m)")
    ax.set_ylabel("relative residual")
    ax.set_title(f"{location_words(result)}: {result['magnitude_gmm']:.1f} g mm at {result['phase_deg']:.1f} deg "
                 f"({result['method']})")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def stroke_words(result):
    """Where eq. 5.36 took voltages through the charge-driven stroke: of both runs, of the case's, of the
    reference's; "" where neither (or open loop)."""
    charged = [which for which, key in (("case", "stack_force"), ("reference", "reference_stack_force"))
               if result.get(key) == "charge"]
    if not charged:
        return ""
    return " through the charge-driven stroke" + ("" if len(charged) == 2 else f" of the {charged[0]}'s stacks")


@quiet_on_closed_pipe
def main(argv=None):
    p = argparse.ArgumentParser(prog="rt-diag", description=__doc__.splitlines()[0].replace("``", "") + (
        " The first line printed says 'location NAME' when the data tell the best candidate apart from every other "
        "one by more than their noise (a 1 % false-location rate), 'not located (best NAME ...)' otherwise; the "
        "second says by how much; the candidates follow, each with its estimate, and the model used."),
                                epilog="Exit status: 0 diagnosed (located or not), 2 bad input (one line naming the "
                                       "file or flag; nothing written).")
    p.add_argument("case", help="recording with the unbalance to find (rt-loop --record)")
    p.add_argument("--reference", required=True,
                   help="recording of the same speeds without it, or a reference saved by rt-loop --save-reference")
    p.add_argument("--method", choices=("ls", "wls"), default="wls",
                   help="least squares, or Huber-weighted least squares by IRLS (default)")
    p.add_argument("--candidates", choices=("planes", "nodes"), default="planes",
                   type=lambda kind: "planes" if kind == "rings" else kind,  # earlier versions' name, still read
                   help="the spec's unbalance planes (default) or every shaft node")
    p.add_argument("--sensors", default="virtual", metavar="NAMES|KINDS",
                   help="the measured channels, comma-separated: virtual (the self-sensed stack displacements, "
                        "default), true (the reference elongations), a sensor kind of the rig description "
                        "(eddy_current, displacement, strain, force) or a [[sensors]] name; a mix is weighed by the "
                        "noise each sensor states (noise_m / noise_n)")
    p.add_argument("--revolutions", type=int, default=16, help="whole revolutions per phasor window (default 16)")
    p.add_argument("--closed-loop", action="store_true",
                   help="the controller ran: subtract the response to the recorded actuator voltages (eq. 5.36)")
    p.add_argument("--voltages", choices=("measured", "command"), default="measured",
                   help="the voltages --closed-loop takes: the stack voltages the driver measured, sampled with the "
                        "displacements (default), or the commands the loop sent, through the modelled command path "
                        "(hold, delay, amplifier lag)")
    p.add_argument("--sampling", choices=DAQ_SAMPLINGS,
                   help="how the DAQ of both recordings held and sampled, instead of the [driver] sampling each "
                        "stored: held (each command held over a sample, every channel sampled at the end of the "
                        "hold, as the sim and the fake DAQ), ideal (every sample a continuous signal's); a saved "
                        "JSON reference keeps its own")
    p.add_argument("--stack-force", choices=STACK_FORCES,
                   help="what drove both runs' stacks' force, for --closed-loop: voltage (the force linear in the "
                        "voltage phasor) or charge (linear in the polarisation charge: each voltage phasor through "
                        "its stroke's describing function at its amplitude, from the model's [stack_electrics]); "
                        "default each recording's own: its [diagnosis] stack_force, else its [sim] stack_force, what "
                        "its plant ran (a real rig's stacks: state [diagnosis] stack_force = \"charge\" when "
                        "recording, or give charge here)")
    p.add_argument("--two-unbalances", action="store_true",
                   help="also estimate two simultaneous unbalances at every separable pair of candidates")
    p.add_argument("--model", metavar="SPEC",
                   help="estimate with this rotor spec (a preset or a TOML path, an updated model from rt-identify "
                        "update) instead of the one the case recording kept; same actuators and sensors")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--plot", help="draw the relative residual along the shaft to this PNG")
    args = p.parse_args(argv)
    try:
        if args.plot:
            check_plot_output(args.plot)  # before the work, not after it
        if args.revolutions < 1:
            raise ValueError(f"--revolutions must be >= 1, got {args.revolutions}")
        model = None if args.model is None else given_model(args.model)  # a bad one before any reading
        print("rt-diag: reading both recordings and taking the 1X phasors (the first run compiles the "
              "filters, about 20 s; cached afterwards) ...", file=sys.stderr, flush=True)
        result = diagnose(args.case, args.reference, model, args.method, args.candidates, args.sensors,
                          args.revolutions, closed_loop=args.closed_loop, two_unbalances=args.two_unbalances,
                          voltages=args.voltages, sampling=args.sampling, stack_force=args.stack_force)
    except (DiagnosisInputError, ValueError) as error:  # OutputError too
        print(f"rt-diag: {error}", file=sys.stderr)
        return 2
    for warning in result.get("warnings", ()):
        print(f"rt-diag: warning: {warning}", file=sys.stderr)
    if args.plot:
        plot(result, args.plot)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{'detected' if result['detected'] else 'no deviation above threshold'}; {location_words(result)}: "
          f"{result['magnitude_gmm']:.2f} g mm at {result['phase_deg']:.2f} deg, "
          f"{result['method']}, {result['iterations']} iterations, "
          f"{len(result['operating_points'])} operating points, {result['windows_dropped']} windows dropped")
    print(separation_line(result))
    pair = result.get("two_unbalances")
    if pair:
        print(f"two unbalances: {pair['location'][0]} {pair['magnitude_gmm'][0]:.2f} g mm at {pair['phase_deg'][0]:.2f} deg "
              f"+ {pair['location'][1]} {pair['magnitude_gmm'][1]:.2f} g mm at {pair['phase_deg'][1]:.2f} deg, "
              f"relative residual {pair['relative_residual']:.4f} (one unbalance: {pair['single_relative_residual']:.4f}), "
              f"margin {pair['margin']:.2f}, {pair['pairs_skipped_inseparable']} inseparable pairs skipped")
    for c in result["candidates"]:
        print(f"  {c['name']:>8} at {c['position_m']:.3f} m: relative residual {c['relative_residual']:.4f}, "
              f"{c['magnitude_gmm']:8.2f} g mm at {c['phase_deg']:7.2f} deg")
    channels = result["channels"]
    print(f"sensors: {result['sensors']} ({len(channels)} channel{'s' if len(channels) != 1 else ''}"
          + (f", weighed {result['sensors_weighed']}" if len(channels) > 1 else "") + ")"
          + (f"; eq. 5.36 with the {result['voltages']} voltages" if result["closed_loop"] else "")
          + stroke_words(result))
    used = result["model"]
    print(f"model: {used['spec']}" + (f" (sha256 {used['sha256'][:12]})" if used["sha256"] else "")
          + f", {used['from']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
