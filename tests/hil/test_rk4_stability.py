"""The plant refuses a reduced model whose damped poles one RK4 step cannot take, naming the pole and the rate.

References: the RK4 stability polynomial's closed forms (|R(iy)| = 1 at y = 2 sqrt 2; the real boundary the
root of 1 + z/2 + z^2/6 + z^3/24, found by numpy.roots), and a run at the rate the refusal states.
"""

import re
import tomllib

import numpy as np
import pytest

from hil.config import dump_toml
from hil.plant import Plant, PlantConfig, SensorNoise, SpeedProfile
from hil.presets import preset_path
from hil.rk4_stability import UnstableStep, rate_needed_hz, rk4_growth
from hil.rotor import RotorModel
from hil.spec import parse_spec

REAL_BOUNDARY = float(np.real(next(r for r in np.roots([1 / 24, 1 / 6, 1 / 2, 1]) if abs(r.imag) < 1e-12)))


def test_the_stability_polynomial_s_boundaries():
    assert REAL_BOUNDARY == pytest.approx(-2.7853, abs=1e-4)
    assert rk4_growth(REAL_BOUNDARY) == pytest.approx(1.0, abs=1e-12)
    assert rk4_growth(1j * 2 * np.sqrt(2)) == pytest.approx(1.0, abs=1e-12)
    assert rk4_growth(1.01 * REAL_BOUNDARY) > 1.0 > rk4_growth(0.99 * REAL_BOUNDARY)
    assert rk4_growth(2.9j) > 1.0 > rk4_growth(2.7j)


@pytest.mark.parametrize("pole", [-1.0e5, -2.0e4 + 5.0e4j])
def test_the_rate_needed_is_where_the_pole_reaches_the_boundary(pole):
    needed = rate_needed_hz(pole, 10_000.0)
    assert rk4_growth(pole / needed) <= 1.0 < rk4_growth(pole / (0.999 * needed))
    if not np.iscomplex(pole):
        assert needed == pytest.approx(pole / REAL_BOUNDARY, rel=1e-3)


def heavy_damper_rotor():
    """The IMS rotor with 1e6 N s/m at its passive bearing: a node of about 9 kg pushed through a damper
    far stiffer than its springs, a real pole near -1.1e5 rad/s."""
    document = tomllib.loads(preset_path().read_text())
    document["bearings"][0]["cyy"] = document["bearings"][0]["czz"] = 1.0e6
    return document, RotorModel(parse_spec(document))


def test_a_pole_too_fast_for_the_step_is_refused_and_the_rate_it_names_steps_it():
    _, rotor = heavy_damper_rotor()
    speed = SpeedProfile.ramp(0.0, 8000.0, 5.0)
    with pytest.raises(UnstableStep) as caught:
        Plant(PlantConfig(rotor, speed=speed, noise=SensorNoise.none()))
    message = str(caught.value)
    assert re.search(r"a pole at -1089\d\d rad/s \(real: overdamped\) at 0 rpm that one RK4 step at 10000 Hz "
                     r"cannot take \(it grows x4\d\d a step\): a loop rate of at least \d+ Hz steps it", message)
    rate = float(re.search(r"at least (\d+) Hz", message).group(1))
    plant = Plant(PlantConfig(rotor, speed=speed, noise=SensorNoise.none(), rate_hz=rate, max_mode_hz=2500.0))
    frames = plant.run(np.zeros((int(rate * 0.5), len(rotor.actuator_names))))
    assert np.isfinite(frames).all()
    with pytest.raises(UnstableStep):
        Plant(PlantConfig(rotor, speed=speed, noise=SensorNoise.none(), rate_hz=0.97 * rate, max_mode_hz=2500.0))


def test_rt_loop_refuses_it_in_one_line(tmp_path, capsys):
    from rt.cli import main

    document, _ = heavy_damper_rotor()
    spec = tmp_path / "heavy.toml"
    spec.write_text(dump_toml(document))
    config = tmp_path / "rig.toml"
    config.write_text(f'[model]\nspec = "{spec}"\n')
    assert main(["--config", str(config), "--pace", "fast", "--duration", "0.1", "--quiet"]) == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert "cannot take" in last and "a loop rate of at least" in last and "Traceback" not in last
