"""The shipped IMS test-bench preset reproduces the rig's numbers (docs/rotor-model.md, "The IMS test-bench preset")."""

import numpy as np
import pytest
from scipy.optimize import brentq

from hil.presets import preset_path
from hil.rotor import load_spec


@pytest.fixture(scope="module")
def rotor():
    return load_spec(preset_path("ims_testbench"))


def test_has_57_nodes_and_the_rotor_mass(rotor):
    assert rotor.shaft_nodes == 57
    assert rotor.total_mass_kg() == pytest.approx(22.5, rel=0.01)


def test_standstill_natural_frequencies_are_109_and_220_hz(rotor):
    distinct = rotor.natural_frequencies_hz(0.0)[::2]
    assert distinct[0] == pytest.approx(109.0, rel=0.01)
    assert distinct[1] == pytest.approx(220.0, rel=0.01)


def test_first_forward_critical_is_crossed_between_6300_and_6700_rpm(rotor):
    def gap(speed_rpm):
        forward = next(m.frequency_hz for m in rotor.modes(speed_rpm) if m.whirl == "forward")
        return forward - speed_rpm / 60.0

    assert 6300.0 <= brentq(gap, 4000.0, 9000.0, xtol=1.0) <= 6700.0


def test_actuator_2h_sees_its_anti_resonance_near_110_hz(rotor):
    freq = np.linspace(80.0, 140.0, 1201)
    magnitude = np.abs(rotor.frf("voltage:2H", "strain_2H", freq))
    assert freq[np.argmin(magnitude)] == pytest.approx(110.0, rel=0.05)


def test_ring_4_is_closest_to_the_active_bearing(rotor):
    spec = rotor.spec
    bearing_x = spec.node_positions_m[spec.active_bearings[0].nodes[0]]
    distance = {p.name: abs(spec.node_positions_m[p.node] - bearing_x) for p in spec.unbalance_planes}
    assert sorted(distance) == ["ring1", "ring2", "ring3", "ring4"]
    assert min(distance, key=distance.get) == "ring4"


def test_sensors_and_stacks_are_those_of_the_rig(rotor):
    kinds = {(s.kind, s.actuator or s.direction) for s in rotor.spec.sensors}
    for actuator in ("2H", "2V", "3H", "3V"):
        assert ("strain", actuator) in kinds and ("force", actuator) in kinds
    eddy_planes = {(s.node, s.direction) for s in rotor.spec.sensors if s.kind == "eddy_current"}
    assert len({node for node, _ in eddy_planes}) == 2 and {d for _, d in eddy_planes} == {"y", "z"}
    assert rotor.spec.actuator_names == ("2H", "2V", "3H", "3V")
    bearing = rotor.spec.active_bearings[0]
    assert bearing.stack_stiffness_n_per_m == pytest.approx(117e6, rel=0.01)
    assert bearing.n_d33_m_per_v == pytest.approx(1.2e-7)
    # eq. 3.9: the blocked force per volt is n k_act d33
    assert rotor.actuator_input("2H").max() == pytest.approx(117e6 * 1.2e-7, rel=0.01)


def test_unknown_preset_lists_the_available_ones():
    with pytest.raises(FileNotFoundError, match=r"available: hp_rotor, hp_rotor_base, hp_rotor_parallel, "
                                                r"hp_rotor_suspension, ims_testbench, long_shaft\)"):
        preset_path("nope")
