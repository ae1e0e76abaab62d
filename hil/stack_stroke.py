"""A stack's stroke per volt at the fundamental when its force follows its polarisation charge.

The plant's charge-driven stack (``[sim] stack_force = "charge"``, :mod:`hil.plant`) takes the force of the voltage
u_q = (C x + sum_j w_j p_j(x)) / C, x the voltage's deviation from the offset and p_j play operators of radius r_j
(the stack's ``[stack_electrics]``). For a sine x = A sin(w t) the fundamental of u_q is D(A) times x's, with

    D(A) = 1 + sum_j (w_j / C) N(r_j / A),
    N(d) = (pi / 2 + asin(1 - 2 d) + 2 (1 - 2 d) sqrt(d (1 - d))) / pi - j (4 / pi) d (1 - d)   for d < 1, else 0,

N the play operator's describing function (its output sticks for an angle of acos(1 - 2 d) after each reversal).
The diagnosis's eq. 5.36 takes the force of a stack's voltage phasor V as the linear one of D(|V|) V.
"""

import numpy as np

# What drives a stack's force: "voltage", the force linear in the voltage (the hysteresis in the charge only);
# "charge", the force linear in the stack's polarisation charge, so that the stroke carries the play operators'
# hysteresis as a real stack's does. The plant's [sim] stack_force, the diagnosis's [diagnosis] stack_force.
STACK_FORCES = ("voltage", "charge")


def play_describing_function(radius_v, amplitude_v):
    """N(r / A): first harmonic of a play operator's output over its sine input's, complex, broadcast over both
    (V; 0 where the amplitude does not exceed the radius, the play stuck)."""
    radius_v, amplitude_v = np.broadcast_arrays(np.asarray(radius_v, dtype=float), np.asarray(amplitude_v, dtype=float))
    moving = amplitude_v > radius_v
    d = np.where(moving, radius_v / np.where(moving, amplitude_v, 1.0), 1.0)
    real = (np.pi / 2 + np.arcsin(1 - 2 * d) + 2 * (1 - 2 * d) * np.sqrt(d * (1 - d))) / np.pi
    return np.where(moving, real - 1j * (4.0 / np.pi) * d * (1 - d), 0.0 + 0.0j)


def stroke_gain(electrics, amplitude_v):
    """D(A) of one stack (a :class:`hil.spec.StackElectrics`) at fundamental amplitudes ``amplitude_v`` (V, any
    shape): the charge-driven stroke's fundamental over the voltage-driven one's, complex, 1 below every play."""
    amplitude_v = np.asarray(amplitude_v, dtype=float)
    gain = np.ones(amplitude_v.shape, dtype=complex)
    for radius_v, weight_f in zip(electrics.play_radii_v, electrics.play_weights_f):
        gain = gain + weight_f / electrics.capacitance_f * play_describing_function(radius_v, amplitude_v)
    return gain
