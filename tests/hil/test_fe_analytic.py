"""The FE model against closed-form rotordynamics: beams, Jeffcott rotor, gyroscopic splitting, gravity."""

import numpy as np
import pytest

from hil import elements
from hil.rotor import RPM_TO_RAD_S, RotorModel
from hil.spec import parse_spec
from tests.hil._specs import STEEL, uniform_shaft

E, RHO, NU = STEEL["youngs_modulus_pa"], STEEL["density_kg_m3"], STEEL["poisson"]


def model(spec):
    return RotorModel(parse_spec(spec))


def timoshenko_pinned_hz(mode, length_m, diameter_m):
    """Closed-form natural frequency of a simply supported Timoshenko beam, mode n."""
    area, inertia = elements.section(diameter_m, 0.0)
    shear = E / (2 * (1 + NU)) * elements.shear_coefficient(NU, 0.0, diameter_m) * area
    k = mode * np.pi / length_m
    # det [[rho A w^2 - kGA k^2, kGA k], [kGA k, rho I w^2 - E I k^2 - kGA]] = 0, quadratic in w^2
    a = RHO * area * RHO * inertia
    b = -(RHO * area * (E * inertia * k * k + shear) + RHO * inertia * shear * k * k)
    c = shear * k * k * (E * inertia * k * k + shear) - (shear * k) ** 2
    w2 = (-b - np.sqrt(b * b - 4 * a * c)) / (2 * a)
    return np.sqrt(w2) / (2 * np.pi)


def euler_bernoulli_pinned_hz(mode, length_m, diameter_m):
    area, inertia = elements.section(diameter_m, 0.0)
    return (mode * np.pi / length_m) ** 2 * np.sqrt(E * inertia / (RHO * area)) / (2 * np.pi)


def lateral_frequencies(rotor, count):
    """Distinct frequencies at standstill (each appears once per plane)."""
    return rotor.natural_frequencies_hz(0.0)[: 2 * count : 2]


def test_slender_shaft_matches_euler_bernoulli_within_half_a_percent():
    rotor = model(uniform_shaft(1.0, 0.01))
    fe = lateral_frequencies(rotor, 4)
    closed = np.array([euler_bernoulli_pinned_hz(n, 1.0, 0.01) for n in (1, 2, 3, 4)])
    np.testing.assert_allclose(fe, closed, rtol=0.005)


def test_short_thick_shaft_matches_timoshenko_where_euler_bernoulli_fails():
    rotor = model(uniform_shaft(0.3, 0.06))
    fe = lateral_frequencies(rotor, 3)
    timoshenko = np.array([timoshenko_pinned_hz(n, 0.3, 0.06) for n in (1, 2, 3)])
    euler = np.array([euler_bernoulli_pinned_hz(n, 0.3, 0.06) for n in (1, 2, 3)])
    np.testing.assert_allclose(fe, timoshenko, rtol=0.005)
    assert np.all(euler / timoshenko - 1 > 0.02)  # shear matters here: EB is >2 % high


def test_matrices_have_the_symmetries_of_eq_3_1():
    rotor = model(uniform_shaft(1.0, 0.03, disks=[{"node": 7, "mass_kg": 5.0, "polar_inertia_kgm2": 0.02,
                                                  "transverse_inertia_kgm2": 0.01}]))
    np.testing.assert_allclose(rotor.M, rotor.M.T, atol=1e-12 * np.abs(rotor.M).max())
    np.testing.assert_allclose(rotor.K, rotor.K.T, atol=1e-12 * np.abs(rotor.K).max())
    np.testing.assert_allclose(rotor.G0, -rotor.G0.T, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(rotor.M) > 0)


@pytest.mark.parametrize("speed_rpm", [1000.0, 3000.0, 6000.0, 9000.0])
def test_jeffcott_rotor_unbalance_response_matches_eq_3_6(speed_rpm):
    length, diameter, disk_mass, unbalance_gmm = 0.6, 0.02, 8.0, 50.0
    spec = uniform_shaft(length, diameter, elements=10, density=1e-3,
                         disks=[{"name": "disk", "node": 5, "mass_kg": disk_mass, "polar_inertia_kgm2": 0.0,
                                 "transverse_inertia_kgm2": 0.0}],
                         sensors=[{"name": "disk_y", "kind": "displacement", "node": 5, "direction": "y"},
                                  {"name": "disk_z", "kind": "displacement", "node": 5, "direction": "z"}],
                         unbalance_planes=[{"name": "disk", "node": 5}])
    rotor = model(spec)
    area, inertia = elements.section(diameter, 0.0)
    shear = elements.shear_coefficient(NU, 0.0, diameter) * E / (2 * (1 + NU)) * area
    stiffness = 1.0 / (length**3 / (48 * E * inertia) + length / (4 * shear))  # bending + shear, midspan load
    omega_n = np.sqrt(stiffness / disk_mass)
    omega = speed_rpm * RPM_TO_RAD_S
    eccentricity = unbalance_gmm * 1e-6 / disk_mass
    expected = eccentricity * omega**2 / (omega_n**2 - omega**2)  # eq. 3.6, signed: < 0 above critical
    response = rotor.unbalance_response("disk", unbalance_gmm, 0.0, speed_rpm)
    assert response["disk_y"].real == pytest.approx(expected, rel=0.005)
    assert abs(response["disk_y"].imag) < 1e-9 * abs(expected)
    assert response["disk_z"] == pytest.approx(-1j * response["disk_y"], rel=1e-9)  # circular forward orbit


@pytest.mark.parametrize("speed_rpm", [0.0, 3000.0, 10000.0])
def test_gyroscopic_splitting_of_a_rigid_disk_rotor_matches_closed_form(speed_rpm):
    half_span, k_bearing, mass, polar, transverse = 0.2, 1e5, 10.0, 0.2, 0.1
    spec = {
        "materials": {"steel": dict(STEEL, density_kg_m3=1e-3)},
        "shaft": [{"length_m": 2 * half_span, "outer_diameter_m": 0.08, "elements": 4}],
        "disks": [{"node": 2, "mass_kg": mass, "polar_inertia_kgm2": polar, "transverse_inertia_kgm2": transverse}],
        "bearings": [{"node": 0, "kyy": k_bearing, "kzz": k_bearing}, {"node": 4, "kyy": k_bearing, "kzz": k_bearing}],
    }
    rotor = model(spec)
    omega = speed_rpm * RPM_TO_RAD_S
    tilt = 2 * k_bearing * half_span**2
    root = np.sqrt((polar * omega) ** 2 + 4 * transverse * tilt)
    forward = (polar * omega + root) / (2 * transverse) / (2 * np.pi)
    backward = (-polar * omega + root) / (2 * transverse) / (2 * np.pi)
    bounce = np.sqrt(2 * k_bearing / mass) / (2 * np.pi)
    modes = rotor.modes(speed_rpm)[:4]
    freqs = sorted(m.frequency_hz for m in modes)
    expected = sorted([bounce, bounce, forward, backward])
    np.testing.assert_allclose(freqs, expected, rtol=0.005)
    if speed_rpm > 0:
        tilt_modes = [m for m in modes if abs(m.frequency_hz - bounce) > 0.01 * bounce]
        by_whirl = {m.whirl: m.frequency_hz for m in tilt_modes}
        assert by_whirl["forward"] == pytest.approx(forward, rel=0.005)
        assert by_whirl["backward"] == pytest.approx(backward, rel=0.005)


def test_static_deflection_under_gravity_matches_hand_calculation():
    length, diameter = 1.2, 0.035
    rotor = model(uniform_shaft(length, diameter, elements=20))
    area, inertia = elements.section(diameter, 0.0)
    q = RHO * area * 9.80665
    shear = elements.shear_coefficient(NU, 0.0, diameter) * E / (2 * (1 + NU)) * area
    expected = 5 * q * length**4 / (384 * E * inertia) + q * length**2 / (8 * shear)
    deflection = rotor.static_deflection("z")
    assert -deflection[rotor.dof(10, "z")] == pytest.approx(expected, rel=0.001)
    assert np.allclose(deflection[0::4], 0.0)  # gravity acts in z only


def test_forward_whirl_label_follows_the_direction_of_rotation():
    rotor = model(uniform_shaft(1.0, 0.03, disks=[{"node": 15, "mass_kg": 5.0, "polar_inertia_kgm2": 0.05,
                                                  "transverse_inertia_kgm2": 0.025}]))
    modes = rotor.modes(10000.0)[:2]
    assert {m.whirl for m in modes} == {"forward", "backward"}
    assert max(modes, key=lambda m: m.frequency_hz).whirl == "forward"


def test_state_space_eigenvalues_are_the_modes():
    rotor = model(uniform_shaft(1.0, 0.03, disks=[{"node": 15, "mass_kg": 5.0, "polar_inertia_kgm2": 0.05,
                                                  "transverse_inertia_kgm2": 0.025}]))
    a, b, c = rotor.state_space(6000.0, inputs=["force:15:y"], outputs=["node:15:y"])
    eig = np.linalg.eigvals(a)
    oscillating = np.sort(eig.imag[eig.imag > 1e-6]) / (2 * np.pi)
    np.testing.assert_allclose(oscillating[:6], rotor.natural_frequencies_hz(6000.0)[:6], rtol=1e-5)  # 1e13 N/m supports
    w = 2 * np.pi * 80.0
    transfer = c @ np.linalg.solve(1j * w * np.eye(a.shape[0]) - a, b)
    assert transfer[0, 0] == pytest.approx(rotor.frf("force:15:y", "node:15:y", [80.0], 6000.0)[0], rel=1e-5)
