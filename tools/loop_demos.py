"""The two closed-loop demonstrations of docs/loop-demos.md, run through the same code path as rt-loop.

Usage: ``python tools/loop_demos.py [--out docs/img]`` (needs the plot extra).
Prints the numbers quoted in docs/loop-demos.md and writes its two PNGs.

1. PPF on a 4000 -> 8000 rpm run-up in 18 s (thesis Fig 4.12): envelope of
   the true 2H bearing displacement against speed, passive and with PPF on
   all four actuators fed by their virtual displacement.
2. FxLMS switched on at 8000 rpm (thesis Fig 4.13): 1X amplitude of the true
   2H and 2V displacement over time, FxLMS on 2H/2V from t = 4 s.
"""

import argparse
from pathlib import Path

import numpy as np

from rt import loop
from rt.build import build
from rt.config import RigConfig

BLOCK = 1000  # 0.1 s envelope blocks


def run(config):
    setup = build(config)
    loop.run_loop(*setup.kernel_args())
    rows, lost = setup.ring.reader().read()
    assert lost == 0, "ring too small for the demo"
    return setup, rows


def envelope(rows, column, last_tick):
    blocks = last_tick // BLOCK
    values = rows[: blocks * BLOCK, column].reshape(blocks, BLOCK)
    return np.sqrt(2) * values.std(axis=1), rows[: blocks * BLOCK, 1].reshape(blocks, BLOCK).mean(axis=1)


def one_x_track(rows, column, speed_rpm, last_tick):
    omega = 2 * np.pi * speed_rpm / 60
    blocks = last_tick // BLOCK
    out, times = [], []
    for b in range(blocks):
        chunk = rows[b * BLOCK:(b + 1) * BLOCK]
        t = chunk[:, 0]
        basis = np.column_stack([np.cos(omega * t), np.sin(omega * t), np.ones_like(t)])
        coeffs, *_ = np.linalg.lstsq(basis, chunk[:, column], rcond=None)
        out.append(abs(coeffs[0] - 1j * coeffs[1]))
        times.append(t.mean())
    return np.array(times), np.array(out)


def ppf_runup(gain=None):
    base = (RigConfig().replace("loop", duration_s=18.0, pace="fast", ring_seconds=18.5)
            .replace("sim", ramp_rpm=(4000.0, 8000.0, 18.0)))
    ticks = int(18.0 * 10_000)
    _, passive = run(base)
    controller = {"mode": "ppf"} if gain is None else {"mode": "ppf", "ppf_gain": gain}
    _, active = run(base.replace("controller", **controller))
    env_passive, speed = envelope(passive, 8, ticks)
    env_active, _ = envelope(active, 8, ticks)
    volts, _ = envelope(active, 12, ticks)
    return speed, env_passive, env_active, volts


def fxlms_switch_on():
    base = RigConfig().replace("loop", duration_s=16.0, pace="fast", ring_seconds=16.5)
    ticks = int(16.0 * 10_000)
    _, rows = run(base.replace("controller", mode="fxlms", fxlms_on_s=4.0))
    tracks = {name: one_x_track(rows, column, 8000.0, ticks) for name, column in (("2H", 8), ("2V", 9))}
    virtual = {name: one_x_track(rows, column, 8000.0, ticks) for name, column in (("2H", 4), ("2V", 5))}
    return tracks, virtual


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/img"))
    args = parser.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    args.out.mkdir(parents=True, exist_ok=True)
    speed, passive, active, volts = ppf_runup()
    reduction = 1 - active.max() / passive.max()
    print(f"PPF run-up: first-resonance peak of true 2H displacement {passive.max() * 1e6:.2f} um passive "
          f"at {speed[passive.argmax()]:.0f} rpm, {active.max() * 1e6:.2f} um with PPF "
          f"(-{100 * reduction:.0f} %); 2H voltage amplitude at most {volts.max():.1f} V")
    _, half_passive, half_active, half_volts = ppf_runup(gain=-1.0e12)
    print(f"PPF run-up with half the gain (g = -1e12): -{100 * (1 - half_active.max() / half_passive.max()):.0f} % "
          f"with at most {half_volts.max():.1f} V")
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(7, 5.5))
    top.plot(speed, passive * 1e6, label="passive")
    top.plot(speed, active * 1e6, label="PPF on virtual displacement")
    top.set_ylabel("2H displacement amplitude (um)")
    top.legend()
    bottom.plot(speed, volts, color="C1")
    bottom.set_ylabel("2H voltage amplitude (V)")
    bottom.set_xlabel("rotational speed (rpm)")
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    fig.suptitle("PPF on a 4000 -> 8000 rpm run-up in 18 s (cf. thesis Fig 4.12)")
    fig.tight_layout()
    fig.savefig(args.out / "ppf_runup.png", dpi=110)
    plt.close(fig)

    tracks, virtual = fxlms_switch_on()
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 5.5))
    for ax, name in zip(axes, ("2H", "2V")):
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
