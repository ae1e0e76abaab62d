"""The assembled FE rotor model: M, D, G0, K, modes, Campbell diagram, unbalance response, FRFs.

Equation of motion (thesis eqs 3.10/3.11)::

    M q'' + (D + Omega G0) q' + K q = F(t) + B_U U(t)

with D = alpha M + beta K + bearing damping (eq. 3.8), Omega the spin speed in
rad/s. DOF order: see :mod:`hil`. After the 4 DOF of each shaft node come,
per active bearing in spec order, its cage (y, slope_y, z, slope_z; y, z for
a one-plane cage) and the stack mass of each of its actuators in spec order (the bearing is built from a
rigid cage body and connections: :mod:`hil.active_bearing`), then every other body
in spec order (a beam body's 4 DOF per node as the shaft's, a point mass's y, z, a rigid body's y,
slope_y, z, slope_z), then the stack mass of every stack connection in spec order. Phasors follow x(t) = Re(X e^{i w t}); an unbalance of U kg m at
angle phi from +y in the direction of rotation acts as F_y = U Omega^2 e^{i phi},
F_z = -i U Omega^2 e^{i phi} (thesis eq. 5.25).

Large models: the matrices are assembled as triplets (:mod:`hil.assembly`) and made dense only when a
dense analysis asks for them (after :func:`hil.memory.require_memory`); the lowest ``count`` modes of a
model above :data:`SPARSE_FROM_DOF` come from the sparse shift-invert solver (:mod:`hil.sparse_modes`),
its FRFs and static deflection from sparse LU solves.
"""

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg

from hil import elements
from hil.active_bearing import compose
from hil.assembly import assemble
from hil.memory import dense_bytes, require_memory
from hil.sparse_modes import eigenpairs_near
from hil.spec import ROTOR_BODY, RotorSpec, SpecError, read_spec

GRAVITY_M_S2 = 9.80665
RPM_TO_RAD_S = 2.0 * np.pi / 60.0
GMM_TO_KGM = 1e-6
SPARSE_FROM_DOF = 1000  # above this many DOF the lowest modes and the solves are sparse (below: dense, as built)
DENSE_EIG_ARRAYS = 10  # (2n, 2n) float64 arrays a dense eig of the first-order pencil holds at its peak (A, B,
# complex vectors, LAPACK's copies and work space): its memory estimate


@dataclass(frozen=True)
class Mode:
    """One eigenmode at a speed: damped natural frequency (Hz), damping ratio, whirl, shape (complex)."""

    frequency_hz: float
    damping_ratio: float
    whirl: str
    shape: np.ndarray


class RotorModel:
    """Matrices and frequency-domain analyses of one rotor spec."""

    def __init__(self, spec):
        if not isinstance(spec, RotorSpec):
            raise TypeError("RotorModel needs a RotorSpec (use load_spec for a file)")
        self.spec = spec
        self.shaft_nodes = spec.node_count
        self.shaft_dofs = 4 * self.shaft_nodes
        self.actuator_names = spec.actuator_names
        # every active bearing as its parts (a cage body, connections, stack connections): hil.active_bearing
        self.active_bearing_parts = tuple(compose(bearing, spec.node_positions_m) for bearing in spec.active_bearings)
        self._bodies = {}  # name -> Body: the active bearings' cages, then the spec's bodies
        self._body_base = {}
        self._stacks = {}  # actuator name -> its StackConnection (an active bearing's, or the spec's own)
        self._stack_dof = {}
        dof = self.shaft_dofs
        for bearing, parts in zip(spec.active_bearings, self.active_bearing_parts):
            dof = self._allot_body(parts.cage, dof)
            stacks = {stack.name: stack for stack in parts.stacks}
            for actuator in bearing.actuators:
                dof = self._allot_stack(stacks[actuator.name], dof)
        for body in spec.bodies:
            dof = self._allot_body(body, dof)
        for connection in spec.stack_connections:
            dof = self._allot_stack(connection, dof)
        self.n_dof = dof
        self._assembled = assemble(self)
        self._actuation = self._assembled.actuation

    # -- DOF bookkeeping -----------------------------------------------------

    def _allot_body(self, body, dof):
        self._bodies[body.name] = body
        self._body_base[body.name] = dof
        return dof + body.dofs

    def _allot_stack(self, connection, dof):
        self._stacks[connection.name] = connection
        self._stack_dof[connection.name] = dof
        return dof + 1

    def _body(self, name):
        if name not in self._bodies:
            raise ValueError(f"unknown body {name!r} (bodies: {self._body_names()})")
        return self._bodies[name]

    def dof(self, node, direction, body=ROTOR_BODY):
        """Index of the lateral displacement of ``node`` of ``body`` (the shaft by default) in ``direction``
        ('y' or 'z'); a rigid body's points have none of their own (:meth:`point_vector`)."""
        if body == ROTOR_BODY:
            if not 0 <= node < self.shaft_nodes:
                raise ValueError(f"node {node} is out of range 0..{self.shaft_nodes - 1}")
            return 4 * node + {"y": 0, "z": 2}[direction]
        spec_body = self._body(body)
        if not 0 <= node < spec_body.nodes:
            raise ValueError(f"node {node} is out of range 0..{spec_body.nodes - 1} of body {body!r}")
        per_node = spec_body.dofs_per_node
        return self._body_base[body] + per_node * node + {"y": 0, "z": per_node // 2}[direction]

    def point_vector(self, node, direction, body=ROTOR_BODY):
        """Vector v (n_dof,) with v @ q = the displacement of ``node`` of ``body`` in ``direction`` ('y' or 'z'):
        one DOF, or a rigid body's translation plus its slope times the point's distance from its centre (m)."""
        if direction not in ("y", "z"):
            raise ValueError(f"direction must be y or z, got {direction!r}")
        spec_body = None if body == ROTOR_BODY else self._body(body)
        vector = np.zeros(self.n_dof)
        if spec_body is None or not spec_body.is_rigid:
            vector[self.dof(node, direction, body)] = 1.0
            return vector
        if not 0 <= node < spec_body.nodes:
            raise ValueError(f"node {node} is out of range 0..{spec_body.nodes - 1} of body {body!r}")
        base = self._body_base[body] + (2 if direction == "z" else 0)
        vector[base] = 1.0
        vector[base + 1] = spec_body.points_m[node] - spec_body.centre_m
        return vector

    def line_vector(self, body, node, line):
        """Vector v with v @ q = the displacement of ``node`` of ``body`` along ``line`` ((y, z) components)."""
        vector = np.zeros(self.n_dof)
        for direction, component in zip(("y", "z"), line):
            if component:
                vector += component * self.point_vector(node, direction, body)
        return vector

    def body_base(self, name):
        """Index of the first DOF of the named body (not the rotor; an active bearing's cage is
        ``BEARING.cage``)."""
        self._body(name)
        return self._body_base[name]

    def stack_connection(self, actuator):
        """The :class:`hil.spec.StackConnection` of the named actuator (an active bearing's composed one)."""
        self._need_actuator(actuator)
        return self._stacks[actuator]

    def stack_dof(self, actuator):
        """Index of the stack-mass displacement of the named actuator (its elongation where the stack stands on
        ground, as an active bearing's: :meth:`elongation_row` in general)."""
        self._need_actuator(actuator)
        return self._stack_dof[actuator]

    def elongation_row(self, actuator):
        """Row r with r @ q = the named stack's elongation (m): its stack mass's displacement less its ``to``
        end's along the stack's line (a stack connection standing on a body), or the stack mass's alone (on
        ground, and every active bearing's stack). What a strain gauge and the mechanical charge read."""
        row = np.zeros(self.n_dof)
        row[self.stack_dof(actuator)] = 1.0
        connection = self.stack_connection(actuator)
        if connection.ends[1] is not None:
            body, node = connection.ends[1]
            row -= self.line_vector(body, node, connection.line)
        return row

    def cage_point(self, actuator):
        """Vector c with c @ q = the displacement, along the actuator's line, of what its contact pushes: its
        stack connection's ``from`` end (an active bearing's: the cage at the actuator's plane)."""
        connection = self.stack_connection(actuator)
        body, node = connection.ends[0]
        return self.line_vector(body, node, connection.line)

    def cage_base(self, bearing_name):
        """Index of the first cage DOF of the named active bearing."""
        return self.body_base(self.active_bearing_parts[self._bearing_index(bearing_name)].cage.name)

    def _bearing_index(self, bearing_name):
        names = [bearing.name for bearing in self.spec.active_bearings]
        if bearing_name not in names:
            raise ValueError(f"unknown active bearing {bearing_name!r} (active bearings: {', '.join(names) or 'none'})")
        return names.index(bearing_name)

    def _need_actuator(self, actuator):
        if actuator not in self._stack_dof:
            names = ", ".join(self.actuator_names) or ("none: the spec has no [[active_bearings]] and no "
                                                        "[[connections]] of kind actuator")
            raise ValueError(f"unknown actuator {actuator!r} (actuators: {names})")

    # -- matrices ----------------------------------------------------------------

    @property
    def is_large(self):
        """True above :data:`SPARSE_FROM_DOF`: analyses that can be sparse are."""
        return self.n_dof > SPARSE_FROM_DOF

    def _dense(self, triplets):
        require_memory(dense_bytes(self.n_dof, 4), f"the dense matrices of {self.spec.name!r} ({self.n_dof} DOF)",
                       "only its lowest modes, FRFs and static deflection can be computed (sparse)")
        return triplets.dense(self.n_dof)

    @cached_property
    def M(self):
        """Mass matrix (n_dof, n_dof), kg and kg m^2."""
        return self._dense(self._assembled.mass)

    @cached_property
    def K(self):
        """Stiffness matrix (n_dof, n_dof), N/m and N m/rad."""
        return self._dense(self._assembled.stiffness)

    @cached_property
    def G0(self):
        """Gyroscopic matrix per rad/s of spin (n_dof, n_dof)."""
        return self._dense(self._assembled.gyroscopic)

    @cached_property
    def connection_damping(self):
        """The bearings' and connections' damping (n_dof, n_dof), N s/m: the part of :attr:`D` that is not
        proportional to M and K (a squeeze-film damper's, a mount's), which couples the undamped modes."""
        return self._dense(self._assembled.bearing_damping)

    @cached_property
    def D(self):
        """Damping matrix alpha M + beta K + bearing damping (n_dof, n_dof), N s/m."""
        return self.spec.alpha_per_s * self.M + self.spec.beta_s * self.K + self.connection_damping

    @cached_property
    def sparse(self):
        """(M, K, D, G0) as scipy.sparse CSR arrays: the same matrices without an n x n array."""
        n = self.n_dof
        mass, stiffness = self._assembled.mass.sparse(n), self._assembled.stiffness.sparse(n)
        damping = (self.spec.alpha_per_s * mass + self.spec.beta_s * stiffness
                   + self._assembled.bearing_damping.sparse(n)).tocsr()
        return mass, stiffness, damping, self._assembled.gyroscopic.sparse(n)

    # -- inputs and outputs ----------------------------------------------------

    def actuator_input(self, actuator):
        """Force vector (N per V) of one actuator's voltage."""
        self._need_actuator(actuator)
        return self._actuation[:, self.actuator_names.index(actuator)].copy()

    def unbalance_force(self, plane, unbalance_gmm=1.0, phase_deg=0.0, speed_rpm=None, omega_rad_s=None):
        """Complex force vector (N) of an unbalance on a named plane (or node int) at a speed."""
        node = self._plane_node(plane)
        omega = omega_rad_s if omega_rad_s is not None else speed_rpm * RPM_TO_RAD_S
        amplitude = unbalance_gmm * GMM_TO_KGM * omega**2 * np.exp(1j * np.radians(phase_deg))
        force = np.zeros(self.n_dof, dtype=complex)
        force[self.dof(node, "y")] = amplitude
        force[self.dof(node, "z")] = -1j * amplitude
        return force

    def _plane_node(self, plane):
        if isinstance(plane, (int, np.integer)):
            self.dof(int(plane), "y")
            return int(plane)
        for candidate in self.spec.unbalance_planes:
            if candidate.name == plane:
                return candidate.node
        names = ", ".join(p.name for p in self.spec.unbalance_planes) or "none defined"
        raise ValueError(f"unknown unbalance plane {plane!r} (planes: {names})")

    def output_row(self, name):
        """Row vector r with r @ q = the named sensor's reading (m, or N for force sensors).

        ``name``: a sensor of the spec, or 'node:N:y' / 'node:N:z' (the shaft's), 'node:BODY:N:y|z', 'stack:ACTUATOR'
        (its elongation).
        """
        if name.startswith("node:"):
            return self._named_point(name, "output", "node")
        if name.startswith("stack:"):
            return self.elongation_row(name.split(":", 1)[1])
        for sensor in self.spec.sensors:
            if sensor.name == name:
                return self._sensor_row(sensor)
        names = ", ".join(s.name for s in self.spec.sensors) or "none defined"
        raise ValueError(f"unknown output {name!r} (sensors: {names}; or node:N:y, node:BODY:N:y, stack:ACTUATOR)")

    def _named_point(self, name, role, kind):
        """The :meth:`point_vector` of ``KIND:N:y|z`` (the shaft's node N) or ``KIND:BODY:N:y|z``; ValueError
        naming the form, or (a well-formed name) what is wrong with it: the body, the node's range."""
        parts = name.split(":")[1:]
        if not (len(parts) in (2, 3) and parts[-1] in ("y", "z") and parts[-2].lstrip("-").isdigit()):
            raise ValueError(f"{role} {name!r} must look like {kind}:N:y, {kind}:N:z or {kind}:BODY:N:y|z "
                             f"(bodies: {self._body_names()})")
        try:
            return self.point_vector(int(parts[-2]), parts[-1], *parts[:-2])
        except ValueError as error:
            raise ValueError(f"{role} {name!r}: {error}") from None

    def _body_names(self):
        return ", ".join((ROTOR_BODY,) + tuple(self._bodies))

    def _sensor_row(self, sensor):
        row = np.zeros(self.n_dof)
        if sensor.kind in ("displacement", "eddy_current") and sensor.line is not None:
            row = self.line_vector(sensor.body, sensor.node, sensor.line)
        elif sensor.kind in ("displacement", "eddy_current"):
            row = self.point_vector(sensor.node, sensor.direction, sensor.body)
        elif sensor.kind == "strain":
            row = self.elongation_row(sensor.actuator)
        else:  # force transmitted through the contact from stack to cage, N
            k = self.spec.stack_of(sensor.actuator).contact_stiffness_n_per_m
            row[self.stack_dof(sensor.actuator)] = k
            row -= k * self.cage_point(sensor.actuator)
        return row

    def sensor_names(self):
        return [sensor.name for sensor in self.spec.sensors]

    # -- analyses --------------------------------------------------------------

    def dynamic_stiffness(self, speed_rpm, freq_hz=None, sparse=False):
        """K_dyn = -M w^2 + i w (D + Omega G0) + K (eq. 5.22); w = Omega unless ``freq_hz`` is given.
        ``sparse``: as a scipy.sparse CSC array (no n x n array)."""
        omega = speed_rpm * RPM_TO_RAD_S
        w = omega if freq_hz is None else 2.0 * np.pi * freq_hz
        if sparse:
            mass, stiffness, damping, gyroscopic = self.sparse
            return (-mass * w * w + 1j * w * (damping + omega * gyroscopic) + stiffness).tocsc()
        return -self.M * w * w + 1j * w * (self.D + omega * self.G0) + self.K

    def solve_dynamic(self, speed_rpm, freq_hz, rhs):
        """K_dyn^-1 rhs at a speed (rpm) and frequency (Hz; None: the rotation's) for ``rhs`` (n_dof,) or
        (n_dof, k) forces (N): the displacements, complex; dense LAPACK for a small model (as built), a sparse
        LU for a large one."""
        if self.is_large:
            return scipy.sparse.linalg.splu(self.dynamic_stiffness(speed_rpm, freq_hz, sparse=True)).solve(
                np.asarray(rhs, dtype=complex))
        return np.linalg.solve(self.dynamic_stiffness(speed_rpm, freq_hz), rhs)

    def unbalance_response(self, plane, unbalance_gmm, phase_deg, speed_rpm):
        """Steady synchronous response to one unbalance: dict sensor name -> complex amplitude (0-peak).

        Displacement, eddy-current and strain sensors in m, force sensors in N.
        """
        if speed_rpm == 0:
            return {name: 0j for name in self.sensor_names()}
        response = self.solve_dynamic(speed_rpm, None, self.unbalance_force(plane, unbalance_gmm, phase_deg, speed_rpm))
        return {sensor.name: complex(self._sensor_row(sensor) @ response) for sensor in self.spec.sensors}

    def input_vector(self, name):
        """Force pattern (N per input unit) of 'voltage:ACTUATOR', 'force:N:y' or 'force:N:z'."""
        kind, _, rest = name.partition(":")
        if kind == "voltage":
            if rest not in self.actuator_names:
                raise ValueError(f"input {name!r}: actuator must be one of {', '.join(self.actuator_names)}")
            return self.actuator_input(rest).astype(complex)
        if kind == "force":
            return self._named_point(name, "input", "force").astype(complex)
        raise ValueError(f"input {name!r} must be voltage:ACTUATOR, force:N:y|z or unbalance:PLANE")

    def frf(self, input_name, output_name, freq_hz, speed_rpm=0.0):
        """Complex FRF from an input to an output at ``freq_hz`` (array).

        'unbalance:PLANE' is the synchronous run-up response per g mm: the
        speed follows the frequency (``speed_rpm`` is ignored).
        """
        freq_hz = np.atleast_1d(np.asarray(freq_hz, dtype=float))
        row = self.output_row(output_name)
        out = np.empty(freq_hz.shape, dtype=complex)
        if input_name.startswith("unbalance:"):
            plane = input_name.split(":", 1)[1]
            for index, f in enumerate(freq_hz):
                speed = 60.0 * f
                force = self.unbalance_force(plane, 1.0, 0.0, speed)
                out[index] = row @ self.solve_dynamic(speed, None, force)
            return out
        vector = self.input_vector(input_name)
        for index, f in enumerate(freq_hz):
            out[index] = row @ self.solve_dynamic(speed_rpm, f, vector)
        return out

    def state_space(self, speed_rpm, inputs=(), outputs=()):
        """(A, B, C) of eq. 3.12 at a speed: x = [q, q'], x' = A x + B u, y = C x.

        ``inputs``: names as for :meth:`input_vector` (columns of B, force per
        unit input); ``outputs``: names as for :meth:`output_row`.
        """
        omega = speed_rpm * RPM_TO_RAD_S
        n = self.n_dof
        require_memory(dense_bytes(2 * n, 3), f"the dense state space of {self.spec.name!r} ({n} DOF)",
                       "a reduced model of its lowest modes is the way for a model this large")
        mass_inverse_k = np.linalg.solve(self.M, self.K)
        mass_inverse_d = np.linalg.solve(self.M, self.D + omega * self.G0)
        a = np.block([[np.zeros((n, n)), np.eye(n)], [-mass_inverse_k, -mass_inverse_d]])
        forces = np.column_stack([self.input_vector(name).real for name in inputs]) if inputs else np.zeros((n, 0))
        b = np.vstack([np.zeros((n, forces.shape[1])), np.linalg.solve(self.M, forces)])
        rows = [self.output_row(name) for name in outputs]
        c = np.hstack([np.vstack(rows), np.zeros((len(rows), n))]) if rows else np.zeros((0, 2 * n))
        return a, b, c

    def modes(self, speed_rpm, count=None):
        """Damped eigenmodes at a speed, sorted by frequency (oscillating modes only: f > 0, damping ratio < 0.99).

        ``count``: the lowest that many (all when None). Above :data:`SPARSE_FROM_DOF` with a ``count``,
        by sparse shift-invert about 0 (:func:`hil.sparse_modes.eigenpairs_near`); otherwise by LAPACK on
        the dense pencil, refused with its memory need where that cannot fit (:func:`hil.memory.require_memory`).
        """
        omega = speed_rpm * RPM_TO_RAD_S
        if count is not None and self.is_large:
            return self._sparse_modes(omega, int(count))
        n = self.n_dof
        require_memory(dense_bytes(2 * n, DENSE_EIG_ARRAYS),
                       f"the dense eigenproblem of {self.spec.name!r} ({n} DOF)",
                       "ask for its lowest modes (rt-model --modes N; RotorModel.modes(speed, count)), which a "
                       "sparse solver finds")
        a = np.block([[np.zeros((n, n)), np.eye(n)], [-self.K, -(self.D + omega * self.G0)]])
        b = np.block([[np.eye(n), np.zeros((n, n))], [np.zeros((n, n)), self.M]])
        values, vectors = scipy.linalg.eig(a, b)
        modes = self._oscillating(values, vectors[:n])
        return modes if count is None else modes[:count]

    def _sparse_modes(self, omega, count):
        """The lowest ``count`` oscillating modes by shift-invert about 0, asking ARPACK for more
        eigenvalues until ``count`` oscillating ones are among them (overdamped ones are found too)."""
        mass, stiffness, damping, gyroscopic = self.sparse
        asked = 2 * count + 10  # a conjugate pair per mode, and room for real (overdamped) eigenvalues
        if asked > self.n_dof // 2:
            raise SpecError(f"the lowest {count} modes of {self.spec.name!r} ({self.n_dof} DOF) are too many for the "
                            f"sparse solver (at most {max(self.n_dof // 4 - 5, 1)}): ask for fewer")
        # ARPACK's Krylov basis (2 n x ncv, ncv = 2 k + 1), its complex Ritz vectors and their copies
        require_memory(3 * (2 * asked + 1) * 2 * self.n_dof * 16,
                       f"the sparse eigensolver's basis for {count} modes of {self.spec.name!r} ({self.n_dof} DOF)",
                       "ask for fewer modes")
        while True:
            values, vectors = eigenpairs_near(mass, (damping + omega * gyroscopic).tocsr(), stiffness, asked)
            modes = self._oscillating(values, vectors)
            if len(modes) >= count or asked >= 2 * self.n_dof - 2:
                return modes[:count]
            asked = min(2 * asked, 2 * self.n_dof - 2)

    def _oscillating(self, values, vectors):
        """Modes of eigenvalues (k,) and displacement parts of their vectors (n_dof, k), sorted by frequency."""
        # Oscillating modes only: stiffness-proportional damping overdamps the highest modes,
        # whose nearly real eigenvalue pairs the gyroscopic coupling tilts slightly off the axis.
        keep = np.isfinite(values) & (values.imag > 1e-6) & (np.abs(values.real) < 0.99 * np.abs(values))
        values, vectors = values[keep], vectors[:, keep]
        order = np.argsort(values.imag)
        modes = []
        y = np.arange(self.shaft_nodes) * 4
        for index in order:
            value, shape = values[index], vectors[:, index]
            spin = np.sum(np.imag(np.conj(shape[y]) * shape[y + 2]))
            whirl = "forward" if spin < 0 else "backward"
            modes.append(Mode(float(value.imag / (2 * np.pi)), float(-value.real / abs(value)), whirl, shape))
        return modes

    def natural_frequencies_hz(self, speed_rpm, count=None):
        """Sorted damped natural frequencies (Hz) at a speed (the lowest ``count``; all when None)."""
        return np.array([mode.frequency_hz for mode in self.modes(speed_rpm, count)])

    def campbell(self, speeds_rpm, count=6, progress=None):
        """(speeds, frequencies (S, count) Hz, whirl labels (S, count)) for the lowest ``count`` modes.
        ``progress``: called with (done, total) after each speed."""
        speeds = np.asarray(speeds_rpm, dtype=float)
        freqs = np.full((speeds.size, count), np.nan)
        whirls = np.full((speeds.size, count), "", dtype=object)
        for i, speed in enumerate(speeds):
            for j, mode in enumerate(self.modes(speed, count)):
                freqs[i, j] = mode.frequency_hz
                whirls[i, j] = mode.whirl
            if progress is not None:
                progress(i + 1, speeds.size)
        return speeds, freqs, whirls

    def critical_speeds(self, speeds_rpm, count=8, progress=None):
        """Speeds where the 1X line crosses one of the lowest ``count`` damped natural frequencies, found on the
        grid ``speeds_rpm`` (ascending) and interpolated linearly between its points: a list of
        (speed_rpm, frequency_hz, whirl) in speed order. ``progress``: as :meth:`campbell`'s."""
        speeds, freqs, whirls = self.campbell(speeds_rpm, count, progress)
        found = []
        for j in range(count):
            gap = freqs[:, j] - speeds / 60.0
            for i in range(speeds.size - 1):
                if np.isfinite(gap[i]) and np.isfinite(gap[i + 1]) and gap[i] > 0 >= gap[i + 1]:
                    t = gap[i] / (gap[i] - gap[i + 1])
                    speed = speeds[i] + t * (speeds[i + 1] - speeds[i])
                    found.append((float(speed), float(speed / 60.0), whirls[i + (t >= 0.5), j]))
        return sorted(found)

    def gravity_load(self, direction="z", acceleration_m_s2=GRAVITY_M_S2):
        """Consistent nodal load vector of gravity acting along -direction, N."""
        load = np.zeros(self.n_dof)
        offset = {"y": 0, "z": 2}[direction]
        _beam_weight(load, self.spec.elements, offset, acceleration_m_s2)
        for disk in self.spec.disks:
            load[4 * disk.node + offset] -= disk.mass_kg * acceleration_m_s2
        for body in self.spec.bodies:
            base = self._body_base[body.name]
            if body.is_mass:
                load[base + offset // 2] -= body.mass_kg * acceleration_m_s2
                continue
            if body.is_rigid:  # its weight at its centre
                load[base + offset] -= body.mass_kg * acceleration_m_s2
                continue
            _beam_weight(load, body.elements, base + offset, acceleration_m_s2)
            for point in body.masses:
                load[base + 4 * point.node + offset] -= point.mass_kg * acceleration_m_s2
        return load

    def static_deflection(self, direction="z"):
        """Static deflection q (m, rad) under gravity along -direction."""
        if self.is_large:
            try:
                lu = scipy.sparse.linalg.splu(self.sparse[1].tocsc())
            except RuntimeError:  # exactly singular
                raise SpecError(f"{self.spec.name!r} has no static deflection: its stiffness is singular (is a body "
                                "free: no bearing, no connection to ground?)") from None
            return lu.solve(self.gravity_load(direction))
        return np.linalg.solve(self.K, self.gravity_load(direction))

    def total_mass_kg(self, rotating_only=True):
        """Mass of the rotor (shaft + disks), or of the whole model, kg."""
        total = _beam_mass_kg(self.spec.elements) + sum(d.mass_kg for d in self.spec.disks)
        if not rotating_only:
            total += sum(ab.cage_mass_kg + len(ab.actuators) * ab.stack_mass_kg for ab in self.spec.active_bearings)
            total += sum(c.stack.stack_mass_kg for c in self.spec.stack_connections)
            for body in self.spec.bodies:
                total += body.mass_kg + sum(p.mass_kg for p in body.masses) + _beam_mass_kg(body.elements)
        return total


def _beam_mass_kg(beam_elements):
    return sum(e.material.density_kg_m3 * elements.section(e.outer_diameter_m, e.inner_diameter_m)[0] * e.length_m
               for e in beam_elements)


def _beam_weight(load, beam_elements, start, acceleration_m_s2):
    """Subtract the consistent nodal weight of beam elements (4 DOF per node) from ``load`` from DOF ``start``
    (the first node's displacement in the loaded direction)."""
    for index, element in enumerate(beam_elements):
        area, _ = elements.section(element.outer_diameter_m, element.inner_diameter_m)
        q = element.material.density_kg_m3 * area * acceleration_m_s2
        L = element.length_m
        at = start + 4 * index
        load[[at, at + 1, at + 4, at + 5]] -= q * np.array([L / 2, L * L / 12, L / 2, -L * L / 12])


def load_spec(path):
    """Read a TOML rotor spec and build its :class:`RotorModel` (SpecError on a bad spec)."""
    return RotorModel(read_spec(path))


__all__ = ["Mode", "RotorModel", "SpecError", "load_spec"]
