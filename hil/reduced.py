"""A rotor model reduced to its lowest undamped modes, with the static correction of the truncated ones.

The plant-free reduction the HIL plant steps (:mod:`hil.plant`) and that other users of a reduced model
(a time-domain diagnosis, a build cache) take without a plant: from a :class:`hil.rotor.RotorModel`,
optionally perturbed, its undamped modes up to ``max_mode_hz`` (mass-normalised shapes Phi, squared
frequencies Lambda), the modal damping Phi' D Phi and gyroscopic matrix Phi' G0 Phi (per rad/s of spin: the
speed-dependent term), the output rows of every declared sensor and every stack's elongation, and for any
input columns B the modal input Phi' B and the static correction::

    eta'' + (Phi' D Phi + Omega Phi' G0 Phi) eta' + Lambda eta = Phi' B u
    y = C Phi eta + C R0 B u - C R1 B u'

with R0 = K^-1 - Phi Lambda^-1 Phi' the static flexibility of the truncated modes and R1 = R0 D R0 its
first-order damping term (module docstring of :mod:`hil.plant`).

**The truncated modes' coupling** (``truncated_modes="coupled"``). Proportional damping alpha M + beta K couples
no two undamped modes; a squeeze-film damper's or a mount's damping Dc (and the gyroscopics Omega G0) does,
and a stiff truncated mode (a stack's own mass on its contact and stack stiffness) that the kept motion
drives through a damper is what a stack behind it reads: without the coupling the HP variants' stacks are
up to 5 % off the full model in the band (docs/rotor-model.md, "Modal reduction": the reduction table).
With the truncated modes quasi-static (their inertia left out) and X = Dc + Omega G0, their displacement
is R0 (B u - X Phi eta') - R1 B u', whose damping force acts back on the kept modes::

    Mr eta'' + (Phi' D Phi + Omega Phi' G0 Phi) eta' + Lambda eta = Phi' B u - Phi' X R0 B u'
    y = C Phi eta - C R0 X Phi eta' + C R0 B u - C R1 B u'

with Mr = I - Phi' Dc R0 Dc Phi (the mass the coupling takes off), re-diagonalised: the kept coordinates
become the modes of (Lambda, Mr), so the plant steps the same form (unit mass, diagonal stiffness; the
kept frequencies rise a little, 2496.77 to 2496.84 Hz at most on the HP rotor). Left out, so that Mr stays
symmetric and independent of the speed: Mr's gyroscopic terms, Omega (Phi' Dc R0 G0 Phi + Phi' G0 R0 Dc Phi)
(skew) and Omega^2 Phi' G0 R0 G0 Phi, the largest error left in the band at the top speed (with them the
HP variants' 0.31 % and 0.61 % would be 0.08 % and 0.17 %); R1's gyroscopic term R0 Omega G0 R0 (smaller
still); and X' = Omega' G0 during a ramp. ``"auto"`` (the default) couples where the model has
bearing or connection damping (Dc: :attr:`hil.rotor.RotorModel.connection_damping`), and keeps the plain static correction where its damping is proportional only (the IMS
preset: its numbers stay those of its regression test; coupling its gyroscopics would take its gyroscopic
cross paths from 6 % to 0.5 % off the full model, tests/hil/test_reduced_model.py).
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


TRUNCATED_MODES = ("auto", "static", "coupled")

LOWEST_COUPLED_MASS = 0.5  # Mr's smallest eigenvalue below which the quasi-static coupling is not trusted


class ReducedModel:
    """The modal reduction of ``rotor`` (a :class:`hil.rotor.RotorModel`) up to ``max_mode_hz``.

    Attributes: ``shapes`` (n_dof, m) the kept coordinates' shapes (mass-normalised undamped modes; with the
    coupling, those re-diagonalised against Mr); ``values`` (m,) their squared frequencies, (rad/s)^2;
    ``mode_frequencies_hz`` (m,); ``modal_damping`` and ``modal_gyroscopic`` (m, m), the latter per rad/s of
    spin; ``output_names`` (o,) every sensor of the spec then ``stack:ACTUATOR`` per actuator; ``outputs``
    (o, n_dof) their rows; ``modal_output`` (o, m); ``coupled`` whether the truncated modes' coupling is in
    (``truncated_modes``: one of :data:`TRUNCATED_MODES`, module docstring), and then ``modal_output_rate``
    (o, m) -C R0 Dc Phi and ``modal_output_rate_gyroscopic`` (o, m) -C R0 G0 Phi per rad/s, the outputs'
    terms in eta' (zeros without it). The model's mass, stiffness, damping and gyroscopics are scaled by
    ``perturb`` first (the gyroscopics with the mass).
    """

    def __init__(self, rotor, max_mode_hz, perturb=Perturbation(), truncated_modes="auto"):
        require_memory(dense_bytes(rotor.n_dof, 8), f"the modal reduction of {rotor.spec.name!r} ({rotor.n_dof} DOF)",
                       "the plant reduces densely; a model this large needs a sparse reduction, not built yet")
        require(truncated_modes in TRUNCATED_MODES,
                f"truncated_modes must be one of {', '.join(TRUNCATED_MODES)}, got {truncated_modes!r}")
        self.rotor, self.max_mode_hz, self.perturb = rotor, float(max_mode_hz), perturb
        self.truncated_modes = truncated_modes
        mass = rotor.M * (1 + perturb.mass)
        self.stiffness = rotor.K * (1 + perturb.stiffness)
        self.damping = rotor.D * (1 + perturb.damping)
        self.connection_damping = rotor.connection_damping * (1 + perturb.damping)
        self.gyroscopic = gyroscopic = rotor.G0 * (1 + perturb.mass)
        self.has_connection_damping = bool(np.any(self.connection_damping))
        self.coupled = truncated_modes == "coupled" or (truncated_modes == "auto" and self.has_connection_damping)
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
        spec = rotor.spec
        self.output_names = tuple(s.name for s in spec.sensors) + tuple(f"stack:{a}" for a in spec.actuator_names)
        self.outputs = np.vstack([rotor.output_row(name) for name in self.output_names])
        m = self.modes_kept
        self.modal_output_rate = np.zeros((len(self.output_names), m))
        self.modal_output_rate_gyroscopic = np.zeros((len(self.output_names), m))
        if self.coupled:
            self._couple()
        self.mode_frequencies_hz = np.sqrt(self.values) / (2 * np.pi)
        self.modal_damping = np.ascontiguousarray(self.shapes.T @ self.damping @ self.shapes)
        self.modal_gyroscopic = np.ascontiguousarray(self.shapes.T @ gyroscopic @ self.shapes)
        self.modal_output = np.ascontiguousarray(self.outputs @ self.shapes)

    def _truncated_flexibility(self, forces):
        """R0 forces (n_dof, k): the truncated modes' static deflection under force columns (n_dof, k)."""
        return np.linalg.solve(self.stiffness, forces) - self.shapes @ ((self.shapes.T @ forces) / self.values[:, None])

    def _couple(self):
        """The truncated modes' coupling (module docstring): Mr, the re-diagonalised coordinates, the output rows
        in eta'. Refused where Mr is far from I (the truncated modes are not quasi-static: keep more)."""
        damper = self._truncated_flexibility(self.connection_damping @ self.shapes)  # R0 Dc Phi (n_dof, m)
        spin = self._truncated_flexibility(self.gyroscopic @ self.shapes)  # R0 G0 Phi
        coupled_mass = np.eye(self.modes_kept) - self.shapes.T @ self.connection_damping @ damper
        coupled_mass = 0.5 * (coupled_mass + coupled_mass.T)
        lowest = float(np.linalg.eigvalsh(coupled_mass).min())
        if lowest < LOWEST_COUPLED_MASS:
            raise ValueError(f"the truncated modes of {self.rotor.spec.name!r} above {self.max_mode_hz:g} Hz couple to "
                             f"the kept ones through its dampers too strongly for a quasi-static correction (the "
                             f"coupled modal mass falls to {lowest:.3g} of the modes' own, below "
                             f"{LOWEST_COUPLED_MASS:g}): keep more modes (max_mode_hz, and a rate that steps them), "
                             "or take truncated_modes = static (the static correction without that coupling)")
        if self.has_connection_damping:
            self.values, turn = scipy.linalg.eigh(np.diag(self.values), coupled_mass)
            self.shapes, damper, spin = self.shapes @ turn, damper @ turn, spin @ turn
        self.modal_output_rate = np.ascontiguousarray(-self.outputs @ damper)
        self.modal_output_rate_gyroscopic = np.ascontiguousarray(-self.outputs @ spin)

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
        (n_dof, k) at ``freq_hz``: the kept modes plus the static correction and its damping term (and the
        truncated modes' coupling where :attr:`coupled`), the model the plant steps."""
        omega = speed_rpm * RPM_TO_RAD_S
        modal, residual, residual_rate = self.reduce_inputs(inputs)
        rate, rate_gyroscopic = self.reduce_input_rates(inputs)
        out = []
        for f in np.atleast_1d(freq_hz):
            w = 2 * np.pi * f
            dynamic = np.diag(self.values - w * w) + 1j * w * (self.modal_damping + omega * self.modal_gyroscopic)
            if self.coupled:
                forcing = modal + 1j * w * (rate + omega * rate_gyroscopic)
                rows = self.modal_output + 1j * w * (self.modal_output_rate + omega * self.modal_output_rate_gyroscopic)
            else:
                forcing, rows = modal, self.modal_output
            out.append(rows @ np.linalg.solve(dynamic, forcing) + residual - 1j * w * residual_rate)
        return np.array(out)

    def reduce_input_rates(self, inputs):
        """(modal input of u' (m, k), the same per rad/s of spin (m, k)) of input columns ``inputs`` (n_dof, k):
        -Phi' Dc R0 B and -Phi' G0 R0 B, the truncated modes' damping force on the kept ones (zeros where not
        :attr:`coupled`)."""
        m, k = self.modes_kept, inputs.shape[1]
        if not self.coupled:
            return np.zeros((m, k)), np.zeros((m, k))
        truncated = self._truncated_flexibility(inputs)
        return (np.ascontiguousarray(-self.shapes.T @ (self.connection_damping @ truncated)),
                np.ascontiguousarray(-self.shapes.T @ (self.gyroscopic @ truncated)))

    def reduce_inputs(self, inputs):
        """(modal input (m, k), static correction R0 (o, k), its damping term R1 (o, k)) of input columns
        ``inputs`` (n_dof, k), forces per input unit.

        Static correction of the truncated modes, to first order in frequency: R0 B and R1 B = R0 D R0 B,
        formed as K^-1 D K^-1 B minus what the kept modes give, and where the model has connection damping
        minus the two cross terms Phi Lambda^-1 Phi' Dc R0 B + R0 Dc Phi Lambda^-1 Phi' B (which proportional
        damping does not have: the kept modes' dynamics carry that coupling, or nothing does).
        """
        shapes, values = self.shapes, self.values
        modal = shapes.T @ inputs
        flexible = np.linalg.solve(self.stiffness, inputs)
        truncated = flexible - shapes @ (modal / values[:, None])
        residual = self.outputs @ truncated
        kept_rate = shapes @ ((self.modal_damping @ (modal / values[:, None])) / values[:, None])
        rate = np.linalg.solve(self.stiffness, self.damping @ flexible) - kept_rate
        if self.has_connection_damping:
            damper = self.connection_damping
            rate = rate - shapes @ ((shapes.T @ (damper @ truncated)) / values[:, None]) \
                - self._truncated_flexibility(damper @ (shapes @ (modal / values[:, None])))
        residual_rate = self.outputs @ rate
        return np.ascontiguousarray(modal), np.ascontiguousarray(residual), np.ascontiguousarray(residual_rate)
