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


def step_excess(z):
    """How much faster than the mode itself one RK4 step grows it: |R(z)| / max(1, |e^z|). A stable pole must
    not grow in a step; an unstable one (Re lambda > 0, the model itself unstable) may grow as it does."""
    z = np.asarray(z, dtype=complex)
    return rk4_growth(z) / np.maximum(1.0, np.abs(np.exp(z)))


EXCESS_LIMIT = 1.0 + 1e-9
RATE_SEARCH_DOUBLINGS = 40  # 2^40 x the rate: no real loop steps faster


def rate_needed_hz(pole, rate_hz):
    """The lowest step rate (Hz) at which one RK4 step grows ``pole`` (rad/s) no faster than the mode grows, to
    0.1 %, >= ``rate_hz``; None when no rate within 2^40 x does (rounding at so small a step)."""
    low, high = float(rate_hz), float(rate_hz)
    for _ in range(RATE_SEARCH_DOUBLINGS):
        if step_excess(pole / high) <= EXCESS_LIMIT:
            break
        low, high = high, 2.0 * high
    else:
        return None
    while high - low > 1e-3 * high:
        middle = 0.5 * (low + high)
        low, high = (middle, high) if step_excess(pole / middle) > EXCESS_LIMIT else (low, middle)
    return high


def check_rk4_stable(reduced, speeds_rad_s, rate_hz):
    """Raise :class:`UnstableStep` when one RK4 step at ``rate_hz`` grows a pole of ``reduced`` (a
    :class:`hil.reduced.ReducedModel`) faster than the mode itself grows (:func:`step_excess`), at any of
    ``speeds_rad_s``. A physically unstable model (a pole with Re > 0 that the step follows) is not refused:
    the loop's safety layer is there for it."""
    worst = None
    for omega in np.unique(np.asarray(speeds_rad_s, dtype=float)):
        poles = np.linalg.eigvals(reduced.first_order_matrix(omega))
        excess = step_excess(poles / rate_hz)
        index = int(np.argmax(excess))
        if excess[index] > EXCESS_LIMIT and (worst is None or excess[index] > worst[2]):
            worst = (omega, poles[index], excess[index])
    if worst is None:
        return
    omega, pole, excess = worst
    needed = rate_needed_hz(pole, rate_hz)
    where = (f"{pole.real:.6g} rad/s (real: overdamped)" if abs(pole.imag) <= 1e-9 * abs(pole) else
             f"{pole.real:.6g} +- {abs(pole.imag):.6g}i rad/s (damping ratio {-pole.real / abs(pole):.3g}, "
             f"{abs(pole.imag) / (2 * np.pi):.4g} Hz)")
    rate = (f"a loop rate of at least {np.ceil(needed):.0f} Hz steps it" if needed is not None else
            "no loop rate steps it")
    raise UnstableStep(
        f"the plant's reduced model has a pole at {where} at {omega / RPM_TO_RAD_S:g} rpm that one RK4 step at "
        f"{rate_hz:g} Hz cannot take (it grows x{rk4_growth(pole / rate_hz):.3g} a step): {rate}; or lower the "
        "damping that makes it fast (a damper's c on a small mass gives a pole near -c / m)")
