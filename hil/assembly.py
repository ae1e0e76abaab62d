"""Assembly of a rotor spec's matrices as triplets: dense for small models, sparse for large ones.

Every element adds its entries (row, column, value) in a fixed order: the shaft elements in axial order,
the disks, the bearings, then each active bearing's parts (:mod:`hil.active_bearing`: its cage, and per
plane its ball bearing, disc spring and stacks), the bodies, the connections and the stack connections.
:meth:`Triplets.dense` sums them entry by entry in that order. Each entry receives its terms in the order
the dense assembly of earlier builds added them (an active bearing's y and z terms, once interleaved per
direction, touch different entries), so a small model's matrices are the same to the bit; :meth:`Triplets.sparse`
gives the CSR matrix of a large one without any n x n array.
"""

from dataclasses import dataclass

import numpy as np
import scipy.sparse

from hil import elements
from hil.spec import StackConnection


class Triplets:
    """Matrix entries in the order they are added: ``rows``, ``cols`` (int), ``values`` (float)."""

    def __init__(self):
        self._rows, self._cols, self._values = [], [], []

    def block(self, start, matrix):
        """Add a square ``matrix`` at rows and columns ``start .. start + len(matrix)``."""
        size = matrix.shape[0]
        index = np.arange(start, start + size)
        self._rows.append(np.repeat(index, size))
        self._cols.append(np.tile(index, size))
        self._values.append(np.asarray(matrix, dtype=float).ravel())

    def entry(self, row, col, value):
        self.block_at(np.array([row]), np.array([col]), np.array([float(value)]))

    def block_at(self, rows, cols, values):
        self._rows.append(np.asarray(rows, dtype=np.int64))
        self._cols.append(np.asarray(cols, dtype=np.int64))
        self._values.append(np.asarray(values, dtype=float))

    def spring(self, stiffness, vector):
        """A spring k v v^T along ``vector`` (n,): the entries k (v_i v_j) where v_i, v_j are non-zero."""
        self.coupling(stiffness, vector, vector)

    def coupling(self, coefficient, row_vector, col_vector):
        """c a b^T: the entries c (a_i b_j) where a_i, b_j are non-zero (a cross-coupled spring's term)."""
        rows, cols = np.flatnonzero(row_vector), np.flatnonzero(col_vector)
        products = coefficient * np.outer(row_vector[rows], col_vector[cols])
        self.block_at(np.repeat(rows, cols.size), np.tile(cols, rows.size), products.ravel())

    def _arrays(self):
        if not self._values:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
        return np.concatenate(self._rows), np.concatenate(self._cols), np.concatenate(self._values)

    def dense(self, n):
        """(n, n) float64: the entries summed in the order they were added."""
        out = np.zeros((n, n))
        rows, cols, values = self._arrays()
        np.add.at(out, (rows, cols), values)
        return out

    def sparse(self, n):
        """(n, n) scipy.sparse CSR array of the summed entries."""
        rows, cols, values = self._arrays()
        matrix = scipy.sparse.csr_array((values, (rows, cols)), shape=(n, n))
        matrix.sum_duplicates()
        matrix.eliminate_zeros()
        return matrix

    @property
    def count(self):
        return sum(v.size for v in self._values)


@dataclass(frozen=True)
class Assembled:
    """The four matrices' triplets and the actuation (n, actuators), N per V."""

    mass: Triplets
    stiffness: Triplets
    gyroscopic: Triplets
    bearing_damping: Triplets
    actuation: np.ndarray


def assemble(model):
    """Triplets of the mass, stiffness, gyroscopic and bearing-damping matrices of a
    :class:`hil.rotor.RotorModel` (its DOF bookkeeping set up), and its actuation."""
    spec, n = model.spec, model.n_dof
    mass, stiffness, gyroscopic, bearing_damping = Triplets(), Triplets(), Triplets(), Triplets()
    _beam(spec.elements, 0, mass, stiffness, gyroscopic)
    for disk in spec.disks:
        m, g = elements.disk(disk.mass_kg, disk.polar_inertia_kgm2, disk.transverse_inertia_kgm2)
        mass.block(4 * disk.node, m)
        gyroscopic.block(4 * disk.node, g)
    for bearing in spec.bearings:
        k, c = elements.bearing(bearing.kyy, bearing.kzz, bearing.kyz, bearing.kzy,
                                bearing.cyy, bearing.czz, bearing.cyz, bearing.czy)
        stiffness.block(4 * bearing.node, k)
        bearing_damping.block(4 * bearing.node, c)
    actuation = np.zeros((n, len(model.actuator_names)))
    for bearing in model.active_bearing_parts:
        _body(model, bearing.cage, mass, stiffness)
        for part in bearing.parts:
            if isinstance(part, StackConnection):
                _stack_connection(model, part, mass, stiffness, actuation)
            else:
                _connection(model, part, stiffness, bearing_damping)
    for body in spec.bodies:
        _body(model, body, mass, stiffness)
    for connection in spec.connections:
        _connection(model, connection, stiffness, bearing_damping)
    for connection in spec.stack_connections:
        _stack_connection(model, connection, mass, stiffness, actuation)
    return Assembled(mass, stiffness, gyroscopic, bearing_damping, actuation)


def _stack_connection(model, connection, mass, stiffness, actuation):
    """from end --contact-- stack mass --stack-- to end (or ground), along its line (y, z, or a line of
    action: the ends' lateral displacements projected on it). The free elongation n d33 U pushes the stack
    mass with k_act n d33 U and the ``to`` end back with as much (eq. 3.9)."""
    stack = connection.stack
    name = connection.name
    stack_dof = model.stack_dof(name)
    (body, node), to = connection.ends
    pushed = model.line_vector(body, node, connection.line)
    support = np.zeros(model.n_dof) if to is None else model.line_vector(to[0], to[1], connection.line)
    moving = np.zeros(model.n_dof)
    moving[stack_dof] = 1.0
    stiffness.spring(stack.contact_stiffness_n_per_m, moving - pushed)
    stiffness.spring(stack.stack_stiffness_n_per_m, moving - support)
    mass.entry(stack_dof, stack_dof, stack.stack_mass_kg)
    column = model.actuator_names.index(name)
    force_per_volt = stack.stack_stiffness_n_per_m * stack.n_d33_m_per_v
    actuation[:, column] -= force_per_volt * support
    actuation[stack_dof, column] += force_per_volt


def _beam(beam_elements, base, mass, stiffness, gyroscopic=None):
    """Beam elements in axial order from DOF ``base`` (4 per node), their gyroscopic blocks where it turns."""
    for index, element in enumerate(beam_elements):
        m, k, g = elements.shaft_element(
            element.length_m, element.outer_diameter_m, element.inner_diameter_m,
            element.material.youngs_modulus_pa, element.material.density_kg_m3, element.material.poisson,
        )
        mass.block(base + 4 * index, m)
        stiffness.block(base + 4 * index, k)
        if gyroscopic is not None:
            gyroscopic.block(base + 4 * index, g)


def _body(model, body, mass, stiffness):
    """A non-rotating body: its beam elements (no gyroscopics) and point masses, one point mass, or a rigid
    body's mass and transverse inertia about its centre."""
    base = model.body_base(body.name)
    if body.is_mass:
        mass.block(base, body.mass_kg * np.eye(2))
        return
    if body.is_rigid:
        inertia = body.transverse_inertia_kgm2
        mass.block(base, np.diag([body.mass_kg, inertia, body.mass_kg, inertia]))
        return
    _beam(body.elements, base, mass, stiffness)
    for point in body.masses:
        mass.block(base + 4 * point.node, np.diag([point.mass_kg, point.transverse_inertia_kgm2,
                                                   point.mass_kg, point.transverse_inertia_kgm2]))


def _connection(model, connection, stiffness, damping):
    """A spring-damper between the (y, z) of two ends, or of one end and ground: with d_y, d_z the rows of
    the ends' relative displacement (:meth:`hil.rotor.RotorModel.point_vector`, a rigid body's point
    included), K = sum_ij k_ij d_i d_j^T, and C likewise (zero coefficients add nothing)."""
    (body, node), to = connection.ends
    relative = {}
    for direction in ("y", "z"):
        relative[direction] = model.point_vector(node, direction, body)
        if to is not None:
            relative[direction] = relative[direction] - model.point_vector(to[1], direction, to[0])
    for coefficients, triplets in (((connection.kyy, connection.kyz, connection.kzy, connection.kzz), stiffness),
                                   ((connection.cyy, connection.cyz, connection.czy, connection.czz), damping)):
        for (row, col), value in zip((("y", "y"), ("y", "z"), ("z", "y"), ("z", "z")), coefficients):
            if value:
                triplets.coupling(value, relative[row], relative[col])
