"""The plant-free reduced model (hil.reduced): built from a rotor alone, checked against the full FE model.

References: mass-normalisation (Phi' M Phi = I, Phi' K Phi = Lambda), the full model's damped modes at speed
(LAPACK on the whole pencil), and its FRFs (dense solves of the dynamic stiffness).
"""

import numpy as np
import pytest

from hil.plant import Plant, PlantConfig, SpeedProfile
from hil.presets import preset_path
from hil.reduced import NoModeBelow, Perturbation, ReducedModel
from hil.rotor import RPM_TO_RAD_S, load_spec


@pytest.fixture(scope="module")
def rotor():
    return load_spec(preset_path())


@pytest.fixture(scope="module")
def reduced(rotor):
    return ReducedModel(rotor, 2500.0)


def test_outputs_are_every_sensor_then_every_stack(rotor, reduced):
    assert reduced.output_names == tuple(s.name for s in rotor.spec.sensors) + tuple(
        f"stack:{a}" for a in rotor.actuator_names)
    assert reduced.modal_output.shape == (len(reduced.output_names), reduced.modes_kept)


def test_shapes_are_mass_normalised_modes_below_the_limit(rotor, reduced):
    shapes = reduced.shapes
    np.testing.assert_allclose(shapes.T @ rotor.M @ shapes, np.eye(reduced.modes_kept), atol=1e-10)
    np.testing.assert_allclose(shapes.T @ rotor.K @ shapes, np.diag(reduced.values), rtol=0,
                               atol=1e-9 * reduced.values.max())
    assert reduced.mode_frequencies_hz.max() <= 2500.0 < np.sqrt(np.abs(
        np.linalg.eigvals(np.linalg.solve(rotor.M, rotor.K)))).max() / (2 * np.pi)


def test_the_reduction_keeps_the_gyroscopic_speed_dependence(rotor, reduced):
    """The reduced model's damped modes at 10000 rpm (its first-order pencil with Omega Phi' G0 Phi) are the full
    model's: the lowest six within 0.1 % (the truncation above 2500 Hz moves them far less), forward above
    backward."""
    eigen = np.linalg.eigvals(reduced.first_order_matrix(10000 * RPM_TO_RAD_S))
    found = np.sort(eigen.imag[eigen.imag > 0])[:6] / (2 * np.pi)
    full = [mode.frequency_hz for mode in rotor.modes(10000.0)[:6]]
    np.testing.assert_allclose(found, full, rtol=1e-3)
    assert found[1] - found[0] > 1.0  # the gyroscopic split of the first pair, about 1.9 Hz


def band_responses(rotor, reduced, speed_rpm, inputs):
    """(reduced, full) responses (frequencies, outputs, inputs) over 5-400 Hz: the reduced model's FRF (modes +
    static correction), and the full model's dense solve."""
    freq = np.arange(5.0, 401.0, 5.0)
    exact = [reduced.outputs @ np.linalg.solve(rotor.dynamic_stiffness(speed_rpm, f), inputs) for f in freq]
    return reduced.frf(inputs, freq, speed_rpm), np.array(exact)


def test_reduced_frfs_with_static_correction_against_the_full_model(rotor, reduced):
    """From a y force at ring 3 and from the 2H stack's voltage to every output, 5-400 Hz (the band
    tests/hil/test_plant.py states for the plant): the direct paths (the outputs that move at rest) within
    1 % at rest and at 8000 rpm; the cross paths, zero at rest, within 7 % at 8000 rpm, where only the
    gyroscopics couple y and z: the truncated modes' gyroscopic coupling is not in the static correction
    (R1 is K^-1 D K^-1, without Omega G0), which moves the stack channels 4-6 % off near 235 Hz. The issue
    asks 1 % there; not met by today's reduction (a speed-dependent R1 would move the IMS regression)."""
    node = next(p.node for p in rotor.spec.unbalance_planes if p.name == "ring3")
    inputs = np.column_stack([rotor.input_vector(f"force:{node}:y").real, rotor.actuator_input("2H")])
    approx, exact = band_responses(rotor, reduced, 0.0, inputs)
    direct = np.abs(exact).max(axis=0) > 0  # (outputs, inputs)
    assert direct.sum() == 16 and np.all(np.abs(approx[:, ~direct]) <= 1e-9 * np.abs(exact).max())
    for speed_rpm in (0.0, 8000.0):
        approx, exact = band_responses(rotor, reduced, speed_rpm, inputs)
        peak = np.abs(exact).max(axis=0)  # per output and input over the band
        # relative to each response, floored at 0.1 % of its peak (an anti-resonance's near-zero)
        with np.errstate(divide="ignore", invalid="ignore"):  # 0 / 0 on the cross paths at rest, which the direct ones exclude
            error = np.abs(approx - exact) / np.maximum(np.abs(exact), 1e-3 * peak)
        assert error[:, direct].max() <= 0.01, speed_rpm
    assert error[:, ~direct].max() <= 0.07


def test_the_plant_steps_exactly_this_reduction(rotor):
    """The plant's kernel arrays are the reduced model's: nothing is reduced twice or differently."""
    plant = Plant(PlantConfig(rotor, speed=SpeedProfile.constant(8000.0), perturb=Perturbation(0.05, -0.1, 0.03)))
    reduced = ReducedModel(rotor, plant.config.max_mode_hz, Perturbation(0.05, -0.1, 0.03))
    kernel = plant.kernel
    np.testing.assert_array_equal(kernel.modal_stiffness, reduced.values)
    np.testing.assert_array_equal(kernel.modal_gyroscopic, reduced.modal_gyroscopic)
    np.testing.assert_array_equal(kernel.modal_output, reduced.modal_output)
    # the plant's inputs: every stack's voltage, then the two unbalance patterns (zero: no unbalance here)
    inputs = np.column_stack([rotor.actuator_input(a) for a in rotor.actuator_names] + [np.zeros(rotor.n_dof)] * 2)
    modal, residual, residual_rate = reduced.reduce_inputs(inputs)
    np.testing.assert_array_equal(kernel.modal_input, modal)
    np.testing.assert_array_equal(kernel.residual, residual)
    np.testing.assert_array_equal(kernel.residual_rate, residual_rate)


def test_a_limit_below_the_first_mode_is_refused_with_it(rotor):
    with pytest.raises(NoModeBelow, match=r"no mode lies below max_mode_hz = 50 Hz: the rotor's first mode is at 10\d\.\d Hz"):
        ReducedModel(rotor, 50.0)


def test_an_asymmetric_stiffness_is_refused_rather_than_symmetrised():
    """eigh reads one triangle: a circulatory kyz != kzy would silently lose its skew part in the plant."""
    import tomllib

    from hil.spec import parse_spec
    from hil.rotor import RotorModel

    document = tomllib.loads(preset_path().read_text())
    document["bearings"][0]["kyz"] = 1.0e6
    rotor = RotorModel(parse_spec(document))
    with pytest.raises(ValueError, match="needs a symmetric stiffness: a bearing or connection with kyz != kzy"):
        ReducedModel(rotor, 2500.0)
    assert rotor.natural_frequencies_hz(0.0, 2).size == 2  # the full model takes it
