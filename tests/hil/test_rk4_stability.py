"""The plant refuses a reduced model whose damped poles one RK4 step cannot take, naming the pole and the rate.

References: the RK4 stability polynomial's closed forms (|R(iy)| = 1 at y = 2 sqrt 2; the real boundary the
root of 1 + z/2 + z^2/6 + z^3/24, found by numpy.roots), and a run at the rate the refusal states.
"""

import re
import tomllib

import numpy as np
import pytest
import scipy.linalg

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


def test_the_coupled_reduction_refuses_a_damper_its_truncated_modes_cannot_follow():
    """1e6 N s/m makes the truncated modes' coupled mass Mr = I - Phi' Dc R0 Dc Phi negative (hil.reduced):
    the default reduction says so and names both ways out, rather than stepping a model it cannot trust."""
    _, rotor = heavy_damper_rotor()
    with pytest.raises(ValueError, match=r"too strongly for a quasi-static correction \(the coupled modal mass "
                                         r"falls to -\d+\.?\d* of the modes' own, below 0\.5\): keep more modes .* or "
                                         r"take truncated_modes = static"):
        Plant(PlantConfig(rotor, noise=SensorNoise.none()))


def test_a_pole_too_fast_for_the_step_is_refused_and_the_rate_it_names_steps_it():
    _, rotor = heavy_damper_rotor()
    speed = SpeedProfile.ramp(0.0, 8000.0, 5.0)
    with pytest.raises(UnstableStep) as caught:
        Plant(PlantConfig(rotor, speed=speed, noise=SensorNoise.none(), truncated_modes="static"))
    message = str(caught.value)
    found = re.search(r"a pole at (-\d+) rad/s \(real: overdamped\) at 0 rpm that one RK4 step at 10000 Hz cannot "
                      r"take \(it grows x(\d+) a step\): a loop rate of at least (\d+) Hz steps it", message)
    pole, growth, rate = (float(v) for v in found.groups())
    # the message's numbers against the closed-form polynomial: the growth of that pole in one step, and the
    # rate that puts it on the real boundary. (The full model's nearest real pole is -1.39e5 rad/s: the
    # undamped-mode reduction misplaces a heavily damped local mode by 27 %, docs/rotor-model.md.)
    assert -1.2e5 < pole < -1.0e5
    assert growth == pytest.approx(rk4_growth(pole / 10_000.0), rel=0.01)
    assert rate == pytest.approx(pole / REAL_BOUNDARY, rel=2e-3)
    plant = Plant(PlantConfig(rotor, speed=speed, noise=SensorNoise.none(), rate_hz=rate, max_mode_hz=2500.0,
                              truncated_modes="static"))
    frames = plant.run(np.zeros((int(rate * 0.5), len(rotor.actuator_names))))
    assert np.isfinite(frames).all()
    with pytest.raises(UnstableStep):
        Plant(PlantConfig(rotor, speed=speed, noise=SensorNoise.none(), rate_hz=0.97 * rate, max_mode_hz=2500.0,
                          truncated_modes="static"))


def test_rt_loop_refuses_it_in_one_line(tmp_path, capsys):
    from rt.cli import main

    document, _ = heavy_damper_rotor()
    spec = tmp_path / "heavy.toml"
    spec.write_text(dump_toml(document))
    config = tmp_path / "rig.toml"
    config.write_text(f'[model]\nspec = "{spec}"\n')
    assert main(["--config", str(config), "--pace", "fast", "--duration", "0.1", "--quiet"]) == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert "too strongly for a quasi-static correction" in last and "Traceback" not in last
    config.write_text(f'[model]\nspec = "{spec}"\n[sim]\ntruncated_modes = "static"\n')
    assert main(["--config", str(config), "--pace", "fast", "--duration", "0.1", "--quiet"]) == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert "cannot take" in last and "a loop rate of at least" in last and "Traceback" not in last


def test_a_physically_unstable_model_is_not_refused():
    """Cross-coupled damping cyz = czy = 5e4 N s/m at the passive bearing makes the model itself unstable (a
    pole with Re > 0 in the full model): the step follows its growth, so the plant builds, and the run grows
    (the loop's safety layer, not the plant, is there for such a rig)."""
    document = tomllib.loads(preset_path().read_text())
    document["bearings"][0]["cyz"] = document["bearings"][0]["czy"] = 5.0e4
    rotor = RotorModel(parse_spec(document))
    n = rotor.n_dof
    full = scipy.linalg.eigvals(np.block([[np.zeros((n, n)), np.eye(n)], [-rotor.K, -rotor.D]]),
                                np.block([[np.eye(n), np.zeros((n, n))], [np.zeros((n, n)), rotor.M]]))
    assert full[np.isfinite(full)].real.max() > 0
    plant = Plant(PlantConfig(rotor, speed=SpeedProfile.constant(0.0), noise=SensorNoise.none()))
    frames = plant.run(np.full((2000, len(rotor.actuator_names)), 510.0))
    true = frames[:, plant.kernel.frame.true:plant.kernel.frame.true + len(rotor.actuator_names)]
    assert np.abs(true[-200:]).max() > 10 * np.abs(true[:200]).max()


def test_the_excess_of_an_unstable_pole_is_against_its_own_growth():
    from hil.rk4_stability import step_excess

    z = 0.01 + 0.2j  # a slowly growing mode, well resolved: RK4 follows e^z to O(z^5)
    assert step_excess(z) == pytest.approx(rk4_growth(z) / abs(np.exp(z)), rel=1e-15)
    assert abs(step_excess(z) - 1.0) < 1e-5 and rk4_growth(z) > 1.0
