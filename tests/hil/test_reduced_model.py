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


@pytest.mark.parametrize("truncated_modes, cross_limit", [("auto", 0.07), ("coupled", 0.0055)])
def test_reduced_frfs_with_static_correction_against_the_full_model(rotor, truncated_modes, cross_limit):
    """From a y force at ring 3 and from the 2H stack's voltage to every output, 5-400 Hz (the band
    tests/hil/test_plant.py states for the plant): the direct paths (the outputs that move at rest) within
    1 % at rest and at 8000 rpm; the cross paths, zero at rest, where only the gyroscopics couple y and z:
    the IMS preset's default (auto: static here, its damping is proportional) leaves the truncated modes'
    gyroscopic coupling out, which moves the stack channels 4-6 % off near 235 Hz (within 7 %); the
    ``coupled`` reduction, an option for it, puts them within the 1 % asked (0.51 %, 0.5 % in the docs)."""
    reduced = ReducedModel(rotor, 2500.0, truncated_modes=truncated_modes)
    assert reduced.coupled == (truncated_modes == "coupled")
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
    assert error[:, ~direct].max() <= cross_limit
    if truncated_modes == "auto":
        assert error[:, ~direct].max() > 0.02  # what the coupling is for


def relative_path_error(approx, exact, floor=0.1):
    """Worst |approx - exact| / |exact| over (points, outputs, inputs) where |exact| is at least ``floor`` x its
    path's largest value (docs/rotor-model.md, "Modal reduction"); paths zero throughout are skipped."""
    peak = np.abs(exact).max(axis=0)
    read = (np.abs(exact) >= floor * peak) & (peak > 0)
    return float((np.abs(approx - exact)[read] / np.abs(exact)[read]).max())


HP_VARIANTS = [("hp_rotor", 2500.0), ("hp_rotor_parallel", 2500.0), ("hp_rotor_suspension", 3000.0)]


@pytest.mark.parametrize("name, max_mode_hz", HP_VARIANTS)
def test_the_hp_variants_reduction_is_within_1_percent_of_the_full_model(name, max_mode_hz):
    """Heavy, non-proportional squeeze-film damping: the default reduction couples the truncated modes
    (auto), and every output's FRF from every stack's voltage (5-400 Hz, at rest and at the top speed) and the
    synchronous response to a unbalance at stage 1, 6 and 10 (10-100 % of the top speed) lie within 1 % of
    the dense solve of the full model wherever the response is at least 10 % of its path's largest. The
    static correction alone misses variant (1) by more than 2 % at its worst output (up to 64 % before R1
    lost its cross terms)."""
    rotor = load_spec(preset_path(name))
    top_rpm = rotor.spec.limits.speed_max_rpm
    voltages = np.column_stack([rotor.actuator_input(a) for a in rotor.actuator_names])
    freq = np.arange(5.0, 401.0, 5.0)
    for truncated_modes in ("auto", "static"):
        reduced = ReducedModel(rotor, max_mode_hz, truncated_modes=truncated_modes)
        assert reduced.coupled == (truncated_modes == "auto")
        worst = 0.0
        for speed_rpm in (0.0, top_rpm):
            exact = np.array([reduced.outputs @ np.linalg.solve(rotor.dynamic_stiffness(speed_rpm, f), voltages)
                              for f in freq])
            worst = max(worst, relative_path_error(reduced.frf(voltages, freq, speed_rpm), exact))
        approx, exact = [], []
        for speed_rpm in np.linspace(0.1, 1.0, 10) * top_rpm:
            forces = np.column_stack([rotor.unbalance_force(plane, 1.0, 0.0, speed_rpm)
                                      for plane in ("stage1", "stage6", "stage10")])
            exact.append(reduced.outputs @ np.linalg.solve(rotor.dynamic_stiffness(speed_rpm), forces))
            parts = reduced.frf(np.hstack([forces.real, forces.imag]), [speed_rpm / 60.0], speed_rpm)[0]
            approx.append(parts[:, :3] + 1j * parts[:, 3:])
        worst = max(worst, relative_path_error(np.array(approx), np.array(exact)))
        if truncated_modes == "auto":
            assert worst <= 0.01, name
        elif name == "hp_rotor":
            assert worst > 0.02


def test_the_coupled_coordinates_are_the_modes_of_the_reduced_mass():
    """With the coupling, the kept coordinates diagonalise (Lambda, Mr): unit mass against
    Mr = I - Phi' Dc R0 Dc Phi (formed here from the undamped modes and a dense K^-1), diagonal stiffness, and
    they span the undamped modes' subspace."""
    rotor = load_spec(preset_path("hp_rotor"))
    plain = ReducedModel(rotor, 2500.0, truncated_modes="static")
    coupled = ReducedModel(rotor, 2500.0)
    phi, values = plain.shapes, plain.values
    flexibility = np.linalg.inv(rotor.K) - phi @ np.diag(1.0 / values) @ phi.T
    dc = rotor.connection_damping
    mass = np.eye(plain.modes_kept) - phi.T @ dc @ flexibility @ dc @ phi
    turn = np.linalg.lstsq(phi, coupled.shapes, rcond=None)[0]  # coupled = phi @ turn
    np.testing.assert_allclose(phi @ turn, coupled.shapes, atol=1e-9 * np.abs(coupled.shapes).max())
    np.testing.assert_allclose(turn.T @ mass @ turn, np.eye(plain.modes_kept), atol=1e-9)
    np.testing.assert_allclose(turn.T @ np.diag(values) @ turn, np.diag(coupled.values), atol=1e-6 * values.max())
    assert 0.95 < np.linalg.eigvalsh(mass).min() < 1.0  # a small correction here, but not none
    with pytest.raises(ValueError, match="truncated_modes must be one of auto, static, coupled, got 'dynamic'"):
        ReducedModel(rotor, 2500.0, truncated_modes="dynamic")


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


def test_the_plant_steps_the_coupled_reduction_with_the_rates_beside():
    """With the coupling the plant's stage inputs are [u, u', Omega u'] and its output columns [eta, eta',
    Omega eta'] (hil.plant.PlantKernel): the reduced model's arrays side by side, nothing else."""
    rotor = load_spec(preset_path("hp_rotor"))
    plant = Plant(PlantConfig(rotor, speed=SpeedProfile.constant(9000.0)))
    reduced = ReducedModel(rotor, plant.config.max_mode_hz)
    assert reduced.coupled
    kernel = plant.kernel
    inputs = np.column_stack([rotor.actuator_input(a) for a in rotor.actuator_names] + [np.zeros(rotor.n_dof)] * 2)
    modal, residual, residual_rate = reduced.reduce_inputs(inputs)
    np.testing.assert_array_equal(kernel.modal_input, np.hstack([modal, *reduced.reduce_input_rates(inputs)]))
    np.testing.assert_array_equal(kernel.modal_output, np.hstack(
        [reduced.modal_output, reduced.modal_output_rate, reduced.modal_output_rate_gyroscopic]))
    np.testing.assert_array_equal(kernel.residual, residual)
    np.testing.assert_array_equal(kernel.residual_rate, residual_rate)
    assert kernel.fused.shape[1] == 2 * reduced.modes_kept + 3 * 3 * inputs.shape[1]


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
