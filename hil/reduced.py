"""A rotor model reduced to its lowest undamped modes, with the static correction of the truncated ones.

The plant-free reduction the HIL plant steps (:mod:`hil.plant`) and that other users of a reduced model
(a time-domain diagnosis, a build cache) take without a plant: from a :class:`hil.rotor.RotorModel`,
optionally perturbed, its undamped modes up to ``max_mode_hz`` (mass-normalised shapes Phi, squared
frequencies Lambda), the modal damping Phi' D Phi and gyroscopic matrix Phi' G0 Phi (per rad/s of spin: the
speed-dependent term), the output rows of every declared sensor and every stack's elongation, and for any
input columns B the modal input Phi' B and the static correction::

    eta'' + (Phi' D Phi + Omega Phi' G0 Phi) eta' + Lambda eta = Phi' B u
    y = C Phi eta + C R0 B u - C R1 B u'

with R0 = K^-1 - Phi Lambda^-1 Phi' the static flexibility of the truncated modes and R1 = K^-1 D K^-1 minus
the same from the kept modes, its first-order damping term (module docstring of :mod:`hil.plant`).
"""

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from dsp._checks import finite_number, require
from hil.memory import dense_bytes, require_memory
from hil.rotor import RPM_TO_RAD_S


@dataclass(frozen=True)
class Perturbation:
    """Relative differences of the plant from the reference model: +0.05 = 5 % more."""

    stiffness: float = 0.0
    damping: float = 0.0
    mass: float = 0.0

    def __post_init__(self):
        for name in ("stiffness", "damping", "mass"):
            require(finite_number(getattr(self, name), name) > -1.0, f"perturb {name} must be > -1 (a fraction)")


class NoModeBelow(ValueError):
    """No undamped mode lies below the reduction's ``max_mode_hz``; ``lowest_hz`` is the first mode's."""

    def __init__(self, max_mode_hz, lowest_hz):
        super().__init__(f"no mode lies below max_mode_hz = {max_mode_hz:g} Hz: the rotor's first mode is at "
                         f"{lowest_hz:.1f} Hz")
        self.max_mode_hz, self.lowest_hz = max_mode_hz, lowest_hz


class ReducedModel:
    """The modal reduction of ``rotor`` (a :class:`hil.rotor.RotorModel`) up to ``max_mode_hz``.

    Attributes: ``shapes`` (n_dof, m) mass-normalised undamped shapes; ``values`` (m,) their squared
    frequencies, (rad/s)^2; ``mode_frequencies_hz`` (m,); ``modal_damping`` and ``modal_gyroscopic`` (m, m),
    the latter per rad/s of spin; ``output_names`` (o,) every sensor of the spec then ``stack:ACTUATOR`` per
    actuator; ``outputs`` (o, n_dof) their rows; ``modal_output`` (o, m). The model's mass, stiffness, damping
    and gyroscopics are scaled by ``perturb`` first (the gyroscopics with the mass).
    """

    def __init__(self, rotor, max_mode_hz, perturb=Perturbation()):
        require_memory(dense_bytes(rotor.n_dof, 8), f"the modal reduction of {rotor.spec.name!r} ({rotor.n_dof} DOF)",
                       "the plant reduces densely; a model this large needs a sparse reduction, not built yet")
        self.rotor, self.max_mode_hz, self.perturb = rotor, float(max_mode_hz), perturb
        mass = rotor.M * (1 + perturb.mass)
        self.stiffness = rotor.K * (1 + perturb.stiffness)
        self.damping = rotor.D * (1 + perturb.damping)
        gyroscopic = rotor.G0 * (1 + perturb.mass)
        asymmetry = np.abs(self.stiffness - self.stiffness.T).max()
        if asymmetry > 1e-12 * np.abs(self.stiffness).max():  # eigh would read the lower triangle only
            raise ValueError(f"the modal reduction of {rotor.spec.name!r} needs a symmetric stiffness: a bearing or "
                             "connection with kyz != kzy (circulatory cross coupling) is not supported by the plant "
                             "yet (rt-model and the diagnosis take it)")
        values, shapes = scipy.linalg.eigh(self.stiffness, mass)
        keep = np.sqrt(np.abs(values)) / (2 * np.pi) <= max_mode_hz
        if not keep.any():
            raise NoModeBelow(max_mode_hz, float(np.sqrt(np.abs(values)).min() / (2 * np.pi)))
        self.values, self.shapes = values[keep], shapes[:, keep]
        self.mode_frequencies_hz = np.sqrt(self.values) / (2 * np.pi)
        spec = rotor.spec
        self.output_names = tuple(s.name for s in spec.sensors) + tuple(f"stack:{a}" for a in spec.actuator_names)
        self.outputs = np.vstack([rotor.output_row(name) for name in self.output_names])
        self.modal_damping = np.ascontiguousarray(self.shapes.T @ self.damping @ self.shapes)
        self.modal_gyroscopic = np.ascontiguousarray(self.shapes.T @ gyroscopic @ self.shapes)
        self.modal_output = np.ascontiguousarray(self.outputs @ self.shapes)

    @property
    def modes_kept(self):
        return self.values.shape[0]

    def first_order_matrix(self, omega_rad_s):
        """(2 m, 2 m) A of eta-state [eta, eta'] at spin ``omega_rad_s``: [[0, I], [-Lambda, -(D_m + Omega G_m)]]."""
        m = self.modes_kept
        return np.block([[np.zeros((m, m)), np.eye(m)],
                         [-np.diag(self.values), -(self.modal_damping + omega_rad_s * self.modal_gyroscopic)]])

    def frf(self, inputs, freq_hz, speed_rpm=0.0):
        """(frequencies, outputs, inputs) complex response of every output to input columns ``inputs``
        (n_dof, k) at ``freq_hz``: the kept modes plus the static correction and its damping term."""
        omega = speed_rpm * RPM_TO_RAD_S
        modal, residual, residual_rate = self.reduce_inputs(inputs)
        out = []
        for f in np.atleast_1d(freq_hz):
            w = 2 * np.pi * f
            dynamic = np.diag(self.values - w * w) + 1j * w * (self.modal_damping + omega * self.modal_gyroscopic)
            out.append(self.modal_output @ np.linalg.solve(dynamic, modal) + residual - 1j * w * residual_rate)
        return np.array(out)

    def reduce_inputs(self, inputs):
        """(modal input (m, k), static correction R0 (o, k), its damping term R1 (o, k)) of input columns
        ``inputs`` (n_dof, k), forces per input unit.

        Static correction of the truncated modes, to first order in frequency:
        (K + i w D)^-1 ~ K^-1 - i w K^-1 D K^-1, minus what the kept modes already give.
        """
        shapes, values = self.shapes, self.values
        modal = shapes.T @ inputs
        flexible = np.linalg.solve(self.stiffness, inputs)
        residual = self.outputs @ (flexible - shapes @ (modal / values[:, None]))
        kept_rate = shapes @ ((self.modal_damping @ (modal / values[:, None])) / values[:, None])
        residual_rate = self.outputs @ (np.linalg.solve(self.stiffness, self.damping @ flexible) - kept_rate)
        return np.ascontiguousarray(modal), np.ascontiguousarray(residual), np.ascontiguousarray(residual_rate)
