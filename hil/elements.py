"""Element matrices of the FE rotor model (ROSS-style: one function per element kind).

Shaft elements are Timoshenko beams with the interdependent interpolation
(exact static shape functions), which gives the classical shear-corrected
stiffness and consistent translational and rotary mass (Friedman and
Kosmatka 1993; Nelson 1980). Per node the DOF order is (y, slope_y, z,
slope_z), so each bending plane's pair is adjacent: an element matrix is the
4x4 plane matrix placed on the y-plane DOFs and again on the z-plane DOFs.

Gyroscopic matrix (multiplied by the spin speed Omega in rad/s): for a disk
with polar inertia Ip the moments conjugate to the two slopes are
``It s_y'' + Ip Omega s_z'`` and ``It s_z'' - Ip Omega s_y'``, so G0 has +Ip
at (slope_y, slope_z) and -Ip at (slope_z, slope_y). For a shaft element
the same structure holds with ``2 x`` its rotary-inertia matrix (polar
section inertia = 2 x diametral for a circular section).
"""

import numpy as np

# Local element DOF order: (y1, sy1, z1, sz1, y2, sy2, z2, sz2)
Y_PLANE = np.array([0, 1, 4, 5])
Z_PLANE = np.array([2, 3, 6, 7])


def shear_coefficient(poisson, inner_diameter_m, outer_diameter_m):
    """Timoshenko shear coefficient of a hollow circular section (Hutchinson 2001 form)."""
    m = inner_diameter_m / outer_diameter_m
    m2 = (1.0 + m * m) ** 2
    return 6.0 * (1.0 + poisson) * m2 / ((7.0 + 6.0 * poisson) * m2 + (20.0 + 12.0 * poisson) * m * m)


def section(outer_diameter_m, inner_diameter_m):
    """(area m^2, diametral second moment m^4) of a hollow circular section."""
    area = np.pi / 4.0 * (outer_diameter_m**2 - inner_diameter_m**2)
    inertia = np.pi / 64.0 * (outer_diameter_m**4 - inner_diameter_m**4)
    return area, inertia


def _both_planes(plane):
    """Place a 4x4 plane matrix on both bending planes of an 8x8 element matrix."""
    out = np.zeros((8, 8))
    out[np.ix_(Y_PLANE, Y_PLANE)] = plane
    out[np.ix_(Z_PLANE, Z_PLANE)] = plane
    return out


def shaft_element(length_m, outer_diameter_m, inner_diameter_m, youngs_modulus_pa, density_kg_m3,
                  poisson, shear=True):
    """(M, K, G0) of one Timoshenko shaft element, each 8x8, SI units.

    ``shear=False`` gives the Euler-Bernoulli limit (Phi = 0), kept for tests.
    """
    L = length_m
    area, inertia = section(outer_diameter_m, inner_diameter_m)
    shear_modulus = youngs_modulus_pa / (2.0 * (1.0 + poisson))
    kappa = shear_coefficient(poisson, inner_diameter_m, outer_diameter_m)
    phi = 12.0 * youngs_modulus_pa * inertia / (kappa * shear_modulus * area * L * L) if shear else 0.0

    k = youngs_modulus_pa * inertia / ((1.0 + phi) * L**3)
    stiffness = k * np.array([
        [12.0, 6.0 * L, -12.0, 6.0 * L],
        [6.0 * L, (4.0 + phi) * L * L, -6.0 * L, (2.0 - phi) * L * L],
        [-12.0, -6.0 * L, 12.0, -6.0 * L],
        [6.0 * L, (2.0 - phi) * L * L, -6.0 * L, (4.0 + phi) * L * L],
    ])

    p2 = phi * phi
    mt = density_kg_m3 * area * L / (210.0 * (1.0 + phi) ** 2)
    a = 70.0 * p2 + 147.0 * phi + 78.0
    b = (35.0 * p2 + 77.0 * phi + 44.0) * L / 4.0
    c = 35.0 * p2 + 63.0 * phi + 27.0
    d = (35.0 * p2 + 63.0 * phi + 26.0) * L / 4.0
    e = (7.0 * p2 + 14.0 * phi + 8.0) * L * L / 4.0
    f = (7.0 * p2 + 14.0 * phi + 6.0) * L * L / 4.0
    translational = mt * np.array([
        [a, b, c, -d],
        [b, e, d, -f],
        [c, d, a, -b],
        [-d, -f, -b, e],
    ])

    mr = density_kg_m3 * inertia / (30.0 * (1.0 + phi) ** 2 * L)
    g = (3.0 - 15.0 * phi) * L
    h = (4.0 + 5.0 * phi + 10.0 * p2) * L * L
    j = (-1.0 - 5.0 * phi + 5.0 * p2) * L * L
    rotary = mr * np.array([
        [36.0, g, -36.0, g],
        [g, h, -g, j],
        [-36.0, -g, 36.0, -g],
        [g, j, -g, h],
    ])

    mass = _both_planes(translational + rotary)
    stiffness_8 = _both_planes(stiffness)
    gyroscopic = np.zeros((8, 8))
    gyroscopic[np.ix_(Y_PLANE, Z_PLANE)] = 2.0 * rotary
    gyroscopic[np.ix_(Z_PLANE, Y_PLANE)] = -2.0 * rotary
    return mass, stiffness_8, gyroscopic


def disk(mass_kg, polar_inertia_kgm2, transverse_inertia_kgm2):
    """(M, G0) of a rigid disk on one node, each 4x4 in (y, slope_y, z, slope_z)."""
    mass = np.diag([mass_kg, transverse_inertia_kgm2, mass_kg, transverse_inertia_kgm2])
    gyroscopic = np.zeros((4, 4))
    gyroscopic[1, 3] = polar_inertia_kgm2
    gyroscopic[3, 1] = -polar_inertia_kgm2
    return mass, gyroscopic


def disk_from_geometry(outer_diameter_m, inner_diameter_m, width_m, density_kg_m3):
    """(mass kg, Ip kg m^2, It kg m^2) of a solid-of-revolution disk."""
    r_o, r_i = outer_diameter_m / 2.0, inner_diameter_m / 2.0
    mass = density_kg_m3 * np.pi * (r_o**2 - r_i**2) * width_m
    polar = 0.5 * mass * (r_o**2 + r_i**2)
    transverse = 0.25 * mass * (r_o**2 + r_i**2) + mass * width_m**2 / 12.0
    return mass, polar, transverse


def bearing(kyy, kzz, kyz=0.0, kzy=0.0, cyy=0.0, czz=0.0, cyz=0.0, czy=0.0):
    """(K, C) of a bearing between a node and ground, 4x4 in (y, slope_y, z, slope_z).

    ``kyz`` is the force in y per unit displacement in z (cross coupling).
    """
    stiffness = np.zeros((4, 4))
    damping = np.zeros((4, 4))
    stiffness[0, 0], stiffness[0, 2], stiffness[2, 0], stiffness[2, 2] = kyy, kyz, kzy, kzz
    damping[0, 0], damping[0, 2], damping[2, 0], damping[2, 2] = cyy, cyz, czy, czz
    return stiffness, damping


SFD_FILMS = {"full": 1.0, "half": 0.5}  # the fraction of the circumference the film carries pressure over


def sfd_damping_n_s_per_m(viscosity_pa_s, journal_radius_m, land_length_m, radial_clearance_m, film="full"):
    """Direct damping (N s/m) of a centred, open-ended short squeeze-film damper (short-bearing theory).

    With the journal centred (eccentricity 0) and the ends open (p = 0 at +-L/2), Reynolds' short-bearing
    equation d/dz(h^3 dp/dz) = 12 mu dh/dt gives p = 6 mu e' cos(theta) (L^2/4 - z^2) / c^3 for a radial
    velocity e'; its resultant over a full (2 pi, uncavitated) film is -pi mu R L^3 e' / c^3, so
    C = pi mu R L^3 / c^3, isotropic, with no direct stiffness and no cross coupling at the centre. ``film``
    ``"half"``: a pi film (the suction half cavitated), half of it. Fluid inertia is not modelled.
    """
    if film not in SFD_FILMS:
        raise ValueError(f"film must be one of {', '.join(SFD_FILMS)}, got {film!r}")
    return SFD_FILMS[film] * np.pi * viscosity_pa_s * journal_radius_m * land_length_m**3 / radial_clearance_m**3
