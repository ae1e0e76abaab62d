"""What the HIL plant's modal reduction costs: kept modes and FRF error against the full FE model.

Usage: `python tools/plant_report.py [--max-mode-hz 2500]`; prints the
markdown table recorded in docs/rotor-model.md.
"""

import argparse

import numpy as np

from hil.plant import Plant, PlantConfig, SensorNoise
from hil.presets import preset_path
from hil.rotor import load_spec

PAIRS = [
    ("voltage:2H", "strain_2H", "voltage:2H"),
    ("voltage:2H", "eddy_a_y", "voltage:2H"),
    ("voltage:3V", "force_3V", "voltage:3V"),
    ("voltage:2V", "strain_3V", "voltage:2V"),
    ("unbalance:ring4:y", "force_2H", "force:46:y"),
    ("unbalance:ring1:z", "eddy_b_z", "force:12:z"),
]


def main():
    parser = argparse.ArgumentParser(prog="python tools/plant_report.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 printed; 2 bad flags.")
    parser.add_argument("--max-mode-hz", type=float, default=2500.0)
    parser.add_argument("--speed-rpm", type=float, default=0.0)
    args = parser.parse_args()
    rotor = load_spec(preset_path())
    plant = Plant(PlantConfig(rotor, noise=SensorNoise.none(), max_mode_hz=args.max_mode_hz))
    freq = np.arange(5.0, 401.0, 1.0)
    print(f"{plant.modes_kept} modes kept (<= {args.max_mode_hz:g} Hz): "
          + ", ".join(f"{f:.0f}" for f in plant.mode_frequencies_hz[::2]) + " Hz (each in y and z)\n")
    print(f"| input | output | max relative FRF error 5-400 Hz at {args.speed_rpm:g} rpm | at |")
    print("| --- | --- | --- | --- |")
    for plant_input, output, model_input in PAIRS:
        reduced = plant.reduced_frf(plant_input, output, freq, args.speed_rpm)
        full = rotor.frf(model_input, output, freq, args.speed_rpm)
        error = np.abs(reduced - full) / np.abs(full)
        print(f"| {plant_input} | {output} | {100 * error.max():.2f} % | {freq[error.argmax()]:g} Hz |")


if __name__ == "__main__":
    main()
