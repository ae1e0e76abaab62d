"""Whether the plant's classical Runge-Kutta step can take every damped pole of its reduced model.

One RK4 step multiplies a mode of pole lambda by R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24, z = lambda T: the
step is stable where |R(z)| <= 1. An undamped mode needs w T <= 2.83 (the plant keeps modes up to 0.4 x the
rate for that); heavy, non-proportional damping (a squeeze-film damper behind a small mass, a very stiff
damper on a light node) adds fast poles near -c/m that no frequency limit catches: on the real axis
R needs z >= -2.785. :func:`check_rk4_stable` finds them from the reduced model's first-order matrix at the
speeds the profile reaches, and refuses the model with the pole and the rate that would step it.
"""

import numpy as np

from hil.rotor import RPM_TO_RAD_S


class UnstableStep(ValueError):
    """A pole of the reduced model outside RK4's stability region at the step rate; the message names it."""


def rk4_growth(z):
    """|R(z)| of one classical Runge-Kutta step, z = lambda T (complex array)."""
    z = np.asarray(z, dtype=complex)
    return np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)


def poles_rad_s(reduced, omega_rad_s):
    """(2 m,) eigenvalues of the reduced model's first-order matrix at spin ``omega_rad_s``, rad/s."""
    m = reduced.modes_kept
    a = np.block([[np.zeros((m, m)), np.eye(m)],
                  [-np.diag(reduced.values), -(reduced.modal_damping + omega_rad_s * reduced.modal_gyroscopic)]])
    return np.linalg.eigvals(a)


def rate_needed_hz(pole, rate_hz):
    """The lowest step rate (Hz) at which ``pole`` (rad/s) is stable, to 0.1 %; >= ``rate_hz``."""
    low, high = float(rate_hz), float(rate_hz)
    while rk4_growth(pole / high) > 1.0:
        low, high = high, 2.0 * high
    while high - low > 1e-3 * high:
        middle = 0.5 * (low + high)
        low, high = (middle, high) if rk4_growth(pole / middle) > 1.0 else (low, middle)
    return high


def check_rk4_stable(reduced, speeds_rad_s, rate_hz):
    """Raise :class:`UnstableStep` when a pole of ``reduced`` (a :class:`hil.reduced.ReducedModel`) at any of
    ``speeds_rad_s`` grows in one RK4 step at ``rate_hz`` (|R(lambda / rate)| > 1 + 1e-12)."""
    worst = None
    for omega in np.unique(np.asarray(speeds_rad_s, dtype=float)):
        poles = poles_rad_s(reduced, omega)
        growth = rk4_growth(poles / rate_hz)
        index = int(np.argmax(growth))
        if growth[index] > 1.0 + 1e-12 and (worst is None or growth[index] > worst[2]):
            worst = (omega, poles[index], growth[index])
    if worst is None:
        return
    omega, pole, growth = worst
    needed = rate_needed_hz(pole, rate_hz)
    where = (f"{pole.real:.6g} rad/s (real: overdamped)" if abs(pole.imag) <= 1e-9 * abs(pole) else
             f"{pole.real:.6g} +- {abs(pole.imag):.6g}i rad/s (damping ratio {-pole.real / abs(pole):.3g}, "
             f"{abs(pole.imag) / (2 * np.pi):.4g} Hz)")
    raise UnstableStep(
        f"the plant's reduced model has a pole at {where} at {omega / RPM_TO_RAD_S:g} rpm that one RK4 step at "
        f"{rate_hz:g} Hz cannot take (it grows x{growth:.3g} a step): a loop rate of at least {np.ceil(needed):.0f} "
        "Hz steps it; or lower the damping that makes it fast (a damper's c on a small mass gives a pole near -c / m)")
