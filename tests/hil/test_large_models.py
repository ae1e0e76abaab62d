"""Large models: triplet assembly, the sparse shift-invert eigensolver, sparse solves, a refusal before a
dense solve that cannot fit.

References: the dense assembly of the build before (digests of the IMS preset's matrices), LAPACK's dense
eigensolvers on the same pencils, the pinned-pinned Euler-Bernoulli beam's closed form, the eigen-equation
residual, and a uniform beam's static deflection under its own weight.
"""

import hashlib
import subprocess
import sys
import textwrap
import tomllib

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse.linalg

from hil.presets import preset_path
from hil.rotor import RPM_TO_RAD_S, SPARSE_FROM_DOF, RotorModel
from hil.sparse_modes import eigenpairs_near, first_order_pencil
from hil.spec import SpecError, parse_spec

# sha256 of M, K, D, G0 and the actuation (float64, C order, in that order) of the IMS preset as the dense
# assembly of commit 65e4700 (the build before the triplet assembly) built them: elementwise arithmetic only,
# the same on any IEEE-754 machine
IMS_MATRICES_SHA256 = "09dd661c255aab0f92eab1b906c2899cc025c135deb936e06d38ca3b87790246"


def long_shaft(elements, damped=True, bearing_n_per_m=None):
    """The long_shaft preset in ``elements`` beam elements (undamped: no damping, no bearing damping;
    ``bearing_n_per_m``: both bearings' stiffness instead of the preset's)."""
    document = tomllib.loads(preset_path("long_shaft").read_text())
    document["shaft"][0]["elements"] = elements
    document["bearings"][1]["node"] = elements
    if bearing_n_per_m is not None:
        for bearing in document["bearings"]:
            bearing["kyy"] = bearing["kzz"] = bearing_n_per_m
    if not damped:
        document["damping"] = {"alpha_per_s": 0.0, "beta_s": 0.0}
        for bearing in document["bearings"]:
            bearing["cyy"] = bearing["czz"] = 0.0
    return RotorModel(parse_spec(document))


def test_the_ims_matrices_are_those_of_the_dense_assembly_bit_for_bit():
    rotor = RotorModel(parse_spec(tomllib.loads(preset_path().read_text())))
    digest = hashlib.sha256()
    for matrix in (rotor.M, rotor.K, rotor.D, rotor.G0, rotor._actuation):
        digest.update(np.ascontiguousarray(matrix).tobytes())
    assert digest.hexdigest() == IMS_MATRICES_SHA256


def test_the_sparse_matrices_are_the_dense_ones():
    rotor = RotorModel(parse_spec(tomllib.loads(preset_path().read_text())))
    for sparse, dense in zip(rotor.sparse, (rotor.M, rotor.K, rotor.D, rotor.G0)):
        np.testing.assert_allclose(sparse.toarray(), dense, rtol=0, atol=1e-15 * np.abs(dense).max())


@pytest.mark.parametrize("speed_rpm", [0.0, 10000.0])
def test_sparse_modes_match_lapack_on_the_whole_damped_spinning_pencil(speed_rpm):
    """The IMS preset (236 DOF: dense by default) solved by both: frequencies and damping ratios of the lowest
    12 modes within 1e-7 (the dense QZ's own error on the low modes of this stiff pencil is of that order,
    far inside the 0.01 % asked of the sparse solver), damping ratios within 1e-4 (a close pair's ratios
    differ there by 1e-5), whirl directions the same."""
    rotor = RotorModel(parse_spec(tomllib.loads(preset_path().read_text())))
    dense = rotor.modes(speed_rpm)[:12]
    sparse = rotor._sparse_modes(speed_rpm * RPM_TO_RAD_S, 12)
    np.testing.assert_allclose([m.frequency_hz for m in sparse], [m.frequency_hz for m in dense], rtol=1e-7)
    np.testing.assert_allclose([m.damping_ratio for m in sparse], [m.damping_ratio for m in dense], rtol=1e-4)
    if speed_rpm:  # at rest a degenerate pair's whirl is any mix of the two
        assert [m.whirl for m in sparse] == [m.whirl for m in dense]


def test_sparse_modes_match_lapack_eigh_on_the_undamped_shaft():
    rotor = long_shaft(300, damped=False)
    assert rotor.is_large
    values = scipy.linalg.eigh(rotor.K, rotor.M, eigvals_only=True, subset_by_index=[0, 19])
    sparse = [m.frequency_hz for m in rotor.modes(0.0, 20)]
    np.testing.assert_allclose(sparse, np.sqrt(values) / (2 * np.pi), rtol=1e-6)


def test_sparse_eigenpairs_solve_the_pencil():
    """Each pair satisfies A x = lambda B x to rounding, x = [q, lambda q] from its displacement part q: its
    backward error ||A x - lambda B x|| / ((||A|| + |lambda| ||B||) ||x||) below 1e-12 (LAPACK's dense solvers
    reach about 1e-15; 1-norms)."""
    rotor = long_shaft(2000)
    mass, stiffness, damping, gyroscopic = rotor.sparse
    spinning = (damping + 10000 * RPM_TO_RAD_S * gyroscopic).tocsr()
    a, b = first_order_pencil(mass, spinning, stiffness)
    values, shapes = eigenpairs_near(mass, spinning, stiffness, 10)
    assert values.shape == (10,) and shapes.shape == (rotor.n_dof, 10)
    norm_a, norm_b = scipy.sparse.linalg.norm(a, 1), scipy.sparse.linalg.norm(b, 1)
    for value, shape in zip(values, shapes.T):
        vector = np.concatenate([shape, value * shape])
        residual = np.linalg.norm(a @ vector - value * (b @ vector))
        assert residual <= 1e-12 * (norm_a + abs(value) * norm_b) * np.linalg.norm(vector)


def test_the_lowest_bending_modes_of_a_slender_shaft_are_the_beams():
    """Pinned-pinned Euler-Bernoulli beam: f_n = n^2 pi / (2 L^2) sqrt(E I / (rho A)), on bearings stiff
    enough to pin it (1e12 N/m). The FE beam is Timoshenko's: shear and rotary inertia lower mode n by the
    fraction (n pi r / L)^2 (1 + E / (kappa G)) / 2 to first order (r = d / 4 the radius of gyration,
    E / (kappa G) = 2 (1 + nu) / kappa with the solid circle's kappa = 6 (1 + nu) / (7 + 6 nu)): 0.08, 0.30
    and 0.68 % for n = 1..3. Within 0.05 % of the corrected closed form (its second-order terms are about
    0.005 %), each mode a degenerate (y, z) pair at rest: exact in exact arithmetic, found by the shift-invert
    solve of a pencil whose stiffness spans 1e12 N/m bearings to 1 mm elements to about 1e-9 of each frequency
    (1.05e-9 measured on a znver4 host), hence 1e-7; a y-z asymmetry in the assembly would split a pair by
    order one."""
    rotor = long_shaft(2000, damped=False, bearing_n_per_m=1e12)
    d, length, e, rho = 0.05, 2.0, 2.1e11, 7850.0
    beam = np.sqrt(e * np.pi * d**4 / 64 / (rho * np.pi * d**2 / 4))
    nu = 0.3
    shear = 1 + 2 * (1 + nu) / (6 * (1 + nu) / (7 + 6 * nu))
    expected = [n * n * np.pi / (2 * length**2) * beam * (1 - 0.5 * (n * np.pi * d / 4 / length) ** 2 * shear)
                for n in (1, 2, 3)]
    found = rotor.natural_frequencies_hz(0.0, 6)
    np.testing.assert_allclose(found[0::2], expected, rtol=5e-4)
    np.testing.assert_allclose(found[0::2], found[1::2], rtol=1e-7)


def test_a_large_model_s_static_deflection_is_the_beam_s():
    """A uniform beam on two springs under its own weight: 5 q L^4 / (384 E I) at mid-span plus the
    springs' (q L / 2) / k; shear adds about 0.1 % for L / d = 40."""
    rotor = long_shaft(2000)
    d, length, e, rho, k = 0.05, 2.0, 2.1e11, 7850.0, 1.0e8
    q = rho * np.pi * d**2 / 4 * 9.80665
    expected = 5 * q * length**4 / (384 * e * np.pi * d**4 / 64) + q * length / 2 / k
    deflection = rotor.static_deflection()[rotor.dof(1000, "z")]
    assert -deflection == pytest.approx(expected, rel=3e-3)
    assert "K" not in rotor.__dict__  # solved sparse: no dense matrix was made


def test_a_large_model_s_frf_is_solved_sparse_and_equals_the_dense_solve():
    """Within 1e-7: at 25 Hz, by the first resonance, the two LU solves differ by 4e-9 (its condition)."""
    rotor = long_shaft(300)
    freq = np.array([10.0, 25.0, 60.0])
    sparse = rotor.frf("force:150:y", "node:150:y", freq, speed_rpm=3000.0)
    dense = np.array([np.linalg.solve(rotor.dynamic_stiffness(3000.0, f), rotor.input_vector("force:150:y"))
                      [rotor.dof(150, "y")] for f in freq])
    np.testing.assert_allclose(sparse, dense, rtol=1e-7)


def test_below_the_threshold_everything_stays_dense():
    rotor = long_shaft(SPARSE_FROM_DOF // 4 - 1)
    assert rotor.n_dof <= SPARSE_FROM_DOF and not rotor.is_large


def test_a_dense_solve_that_cannot_fit_is_refused_before_it_starts_and_the_sparse_one_runs():
    """Under a 3 GB address-space limit: the 5000-element shaft's dense matrices (12.8 GB) and dense
    eigenproblem are refused in one line naming the need and the way out; its lowest modes are found."""
    script = textwrap.dedent("""
        import resource
        resource.setrlimit(resource.RLIMIT_AS, (3 * 2**30, 3 * 2**30))
        from hil.memory import ModelTooLarge
        from hil.presets import preset_path
        from hil.rotor import load_spec
        rotor = load_spec(preset_path("long_shaft"))
        for attempt in (lambda: rotor.M, lambda: rotor.modes(0.0)):
            try:
                attempt()
                print("not refused")
            except ModelTooLarge as error:
                print(error)
        print(rotor.natural_frequencies_hz(0.0, 2))
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    matrices, eigenproblem, frequencies = done.stdout.strip().splitlines()
    assert matrices.startswith("the dense matrices of 'long shaft' (20004 DOF) needs 12.8 GB, more than this "
                               "process may use (")
    assert "only its lowest modes, FRFs and static deflection can be computed (sparse)" in matrices
    assert eigenproblem.startswith("the dense eigenproblem of 'long shaft' (20004 DOF) needs 128 GB")
    assert "ask for its lowest modes (rt-model --modes N" in eigenproblem
    beam = np.pi / (2 * 2.0**2) * np.sqrt(2.1e11 * 0.05**2 / 16 / 7850.0)  # the pinned beam's first mode, Hz
    first = [float(v) for v in frequencies.strip("[]").split()]
    assert first == pytest.approx([beam, beam], rel=5e-3)


def test_a_free_rotor_s_modes_sparse_are_the_dense_ones():
    """No bearing: rigid-body poles at 0 and -alpha make the pencil singular at the first shifts; the solver moves
    its shift until every pair's backward error is at rounding (1e-14 here), and finds LAPACK's modes within 1e-5
    (the dense QZ on this nearly singular pencil is good to a few 1e-6; the claim is 0.01 %)."""
    document = tomllib.loads(preset_path("long_shaft").read_text())
    document.pop("bearings")
    document["shaft"][0]["elements"] = 60
    rotor = RotorModel(parse_spec(document))
    for speed_rpm in (0.0, 5000.0):
        sparse = [m.frequency_hz for m in rotor._sparse_modes(speed_rpm * RPM_TO_RAD_S, 6)]
        dense = [m.frequency_hz for m in rotor.modes(speed_rpm)[:6]]
        np.testing.assert_allclose(sparse, dense, rtol=1e-5)


def test_too_many_sparse_modes_are_refused_in_one_line():
    rotor = long_shaft(300)
    with pytest.raises(SpecError, match=r"the lowest 400 modes of 'long shaft' \(1204 DOF\) are too many for the "
                                        r"sparse solver \(at most 296\): ask for fewer"):
        rotor.modes(0.0, 400)
