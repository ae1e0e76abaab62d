"""The two closed-loop demonstrations of docs/loop-demos.md, run through the same code path as rt-loop.

Usage: `python tools/loop_demos.py --out FOLDER` (needs the plot extra).
Prints the numbers quoted in docs/loop-demos.md and writes its two PNGs.

1. PPF on a 4000 -> 8000 rpm run-up in 18 s (thesis Fig 4.12): envelope of
   the true displacement at the first actuator (IMS: 2H) against speed,
   passive and with PPF on all actuators fed by their virtual displacement.
2. FxLMS switched on at 8000 rpm (thesis Fig 4.13): 1X amplitude of the true
   displacement at the FxLMS actuators (IMS: 2H and 2V) over time, FxLMS on
   from t = 4 s.
"""

import argparse
from pathlib import Path

import numpy as np

from rt import loop
from hil import layout as names
from hil.rig import controller_channels
from rt.build import build
from hil.config import RigConfig

BLOCK = 1000  # 0.1 s envelope blocks


def run(config):
    setup = build(config)
    loop.run_loop(*setup.kernel_args())
    rows, lost = setup.ring.reader().read()
    assert lost == 0, "ring too small for the demo"
    return setup, rows


def envelope(setup, rows, name, last_tick):
    """(envelope of ring column ``name`` per block, mean speed per block)."""
    blocks = last_tick // BLOCK
    values = rows[: blocks * BLOCK, setup.layout.ring_column(name)].reshape(blocks, BLOCK)
    speed = rows[: blocks * BLOCK, setup.layout.ring.speed].reshape(blocks, BLOCK).mean(axis=1)
    return np.sqrt(2) * values.std(axis=1), speed


def one_x_track(setup, rows, name, speed_rpm, last_tick):
    """(block mid times, 1X amplitude of ring column ``name`` per block)."""
    omega = 2 * np.pi * speed_rpm / 60
    blocks = last_tick // BLOCK
    column = setup.layout.ring_column(name)
    out, times = [], []
    for b in range(blocks):
        chunk = rows[b * BLOCK:(b + 1) * BLOCK]
        t = chunk[:, setup.layout.ring.time]
        basis = np.column_stack([np.cos(omega * t), np.sin(omega * t), np.ones_like(t)])
        coeffs, *_ = np.linalg.lstsq(basis, chunk[:, column], rcond=None)
        out.append(abs(coeffs[0] - 1j * coeffs[1]))
        times.append(t.mean())
    return np.array(times), np.array(out)


def ppf_runup(gain=None):
    base = (RigConfig().replace("loop", duration_s=18.0, pace="fast", ring_seconds=18.5)
            .replace("sim", ramp_rpm=(4000.0, 8000.0, 18.0)))
    ticks = int(18.0 * 10_000)
    setup, passive = run(base)
    controller = {"mode": "ppf"} if gain is None else {"mode": "ppf", "ppf_gain": gain}
    _, active = run(base.replace("controller", **controller))
    first = setup.layout.actuators[0]
    env_passive, speed = envelope(setup, passive, names.displacement("true", first), ticks)
    env_active, _ = envelope(setup, active, names.displacement("true", first), ticks)
    volts, _ = envelope(setup, active, names.command(first), ticks)
    return first, speed, env_passive, env_active, volts


def fxlms_switch_on():
    base = RigConfig().replace("loop", duration_s=16.0, pace="fast", ring_seconds=16.5)
    ticks = int(16.0 * 10_000)
    config = base.replace("controller", mode="fxlms", fxlms_on_s=4.0)
    setup, rows = run(config)
    _, actuators, _ = controller_channels(config, setup.rotor)
    tracks = {a: one_x_track(setup, rows, names.displacement("true", a), 8000.0, ticks) for a in actuators}
    virtual = {a: one_x_track(setup, rows, names.displacement("virtual", a), 8000.0, ticks) for a in actuators}
    return tracks, virtual


def main():
    parser = argparse.ArgumentParser(prog="python tools/loop_demos.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 printed and written; non-zero when a run failed or matplotlib is missing.")
    parser.add_argument("--out", type=Path, required=True,
                        help="folder for the PNGs (made if missing; docs/img holds the documented ones)")
    args = parser.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    args.out.mkdir(parents=True, exist_ok=True)
    first, speed, passive, active, volts = ppf_runup()
    reduction = 1 - active.max() / passive.max()
    print(f"PPF run-up: first-resonance peak of true {first} displacement {passive.max() * 1e6:.2f} um passive "
          f"at {speed[passive.argmax()]:.0f} rpm, {active.max() * 1e6:.2f} um with PPF "
          f"(-{100 * reduction:.0f} %); {first} voltage amplitude at most {volts.max():.1f} V")
    _, _, half_passive, half_active, half_volts = ppf_runup(gain=-1.0e12)
    print(f"PPF run-up with half the gain (g = -1e12): -{100 * (1 - half_active.max() / half_passive.max()):.0f} % "
          f"with at most {half_volts.max():.1f} V")
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(7, 5.5))
    top.plot(speed, passive * 1e6, label="passive")
    top.plot(speed, active * 1e6, label="PPF on virtual displacement")
    top.set_ylabel(f"{first} displacement amplitude (um)")
    top.legend()
    bottom.plot(speed, volts, color="C1")
    bottom.set_ylabel(f"{first} voltage amplitude (V)")
    bottom.set_xlabel("rotational speed (rpm)")
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    fig.suptitle("PPF on a 4000 -> 8000 rpm run-up in 18 s (cf. thesis Fig 4.12)")
    fig.tight_layout()
    fig.savefig(args.out / "ppf_runup.png", dpi=110)
    plt.close(fig)

    tracks, virtual = fxlms_switch_on()
    fig, axes = plt.subplots(len(tracks), 1, sharex=True, figsize=(7, 5.5), squeeze=False)
    axes = axes[:, 0]
    for ax, name in zip(axes, tracks):
        t, amp = tracks[name]
        tv, av = virtual[name]
        before = amp[(t > 2.0) & (t < 4.0)].mean()
        after = amp[(t > 11.0) & (t < 12.0)].mean()
        print(f"FxLMS at 8000 rpm, {name}: 1X true displacement {before * 1e6:.3f} um before, "
              f"{after * 1e6:.4f} um 7-8 s after switch-on (-{100 * (1 - after / before):.1f} %)")
        ax.plot(t, amp * 1e6, label="true (strain gauge)")
        ax.plot(tv, av * 1e6, "--", label="virtual (self-sensing)")
        ax.axvline(4.0, color="k", lw=0.8)
        ax.set_ylabel(f"{name} 1X amplitude (um)")
        ax.grid(alpha=0.3)
        ax.legend()
    axes[-1].set_xlabel("time (s); FxLMS on at 4 s")
    fig.suptitle("FxLMS switched on at 8000 rpm (cf. thesis Fig 4.13)")
    fig.tight_layout()
    fig.savefig(args.out / "fxlms_switch_on.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
