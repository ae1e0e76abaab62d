"""Assembly of a rotor spec's matrices as triplets: dense for small models, sparse for large ones.

Every element adds its entries (row, column, value) in a fixed order: the shaft elements in axial order,
the disks, the bearings, then each active bearing (its cage, and per plane and direction its ball bearing,
disc spring, contact and stack). :meth:`Triplets.dense` sums them entry by entry in that order, which is
the order the dense assembly of earlier builds added them in, so a small model's matrices are the same to
the bit; :meth:`Triplets.sparse` gives the CSR matrix of a large one without any n x n array.
"""

from dataclasses import dataclass

import numpy as np
import scipy.sparse

from hil import elements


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
        nonzero = np.flatnonzero(vector)
        products = stiffness * np.outer(vector[nonzero], vector[nonzero])
        self.block_at(np.repeat(nonzero, nonzero.size), np.tile(nonzero, nonzero.size), products.ravel())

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
    for bearing in spec.active_bearings:
        _active_bearing(model, bearing, mass, stiffness, actuation)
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
    """A non-rotating body: its beam elements (no gyroscopics) and point masses, or one point mass."""
    base = model.body_base(body.name)
    if body.is_mass:
        mass.block(base, body.mass_kg * np.eye(2))
        return
    _beam(body.elements, base, mass, stiffness)
    for point in body.masses:
        mass.block(base + 4 * point.node, np.diag([point.mass_kg, point.transverse_inertia_kgm2,
                                                   point.mass_kg, point.transverse_inertia_kgm2]))


def _connection(model, connection, stiffness, damping):
    """A spring-damper between the (y, z) of two ends, or of one end and ground: [[K, -K], [-K, K]]."""
    k = np.array([[connection.kyy, connection.kyz], [connection.kzy, connection.kzz]])
    c = np.array([[connection.cyy, connection.cyz], [connection.czy, connection.czz]])
    ends = [end for end in connection.ends if end is not None]
    dofs = np.array([[model.dof(node, d, body) for d in ("y", "z")] for body, node in ends])  # (ends, 2)
    signs = np.array([1.0, -1.0])[: len(ends)]
    for matrix, triplets in ((k, stiffness), (c, damping)):
        for a in range(len(ends)):
            for b in range(len(ends)):
                rows = np.repeat(dofs[a], 2)
                cols = np.tile(dofs[b], 2)
                triplets.block_at(rows, cols, (signs[a] * signs[b] * matrix).ravel())


def _active_bearing(model, ab, mass, stiffness, actuation):
    """Thesis Fig 3.10: per plane and direction ball bearing (rotor - cage) and disc spring (cage - ground);
    where an actuator acts, contact (stack mass - cage) and stack (stack mass - ground) pushed by its free
    elongation n d33 U (eq. 3.9)."""
    cage = model.cage_base(ab.name)
    if ab.cage_dofs == 2:
        mass.entry(cage, cage, ab.cage_mass_kg)
        mass.entry(cage + 1, cage + 1, ab.cage_mass_kg)
    else:
        mass.entry(cage, cage, ab.cage_mass_kg)
        mass.entry(cage + 2, cage + 2, ab.cage_mass_kg)
        mass.entry(cage + 1, cage + 1, ab.cage_inertia_kgm2)
        mass.entry(cage + 3, cage + 3, ab.cage_inertia_kgm2)
    acting = {(a.node, a.direction): a for a in ab.actuators}
    columns = {name: column for column, name in enumerate(model.actuator_names)}
    for node in ab.nodes:
        for direction in ("y", "z"):
            rotor = np.zeros(model.n_dof)
            rotor[model.dof(node, direction)] = 1.0
            cage_point = model.cage_vector(ab, node, direction)
            stiffness.spring(ab.ball_bearing_stiffness_n_per_m, rotor - cage_point)
            stiffness.spring(ab.disc_spring_stiffness_n_per_m, cage_point)
            actuator = acting.get((node, direction))
            if actuator is None:
                continue
            stack_dof = model.stack_dof(actuator.name)
            stack = np.zeros(model.n_dof)
            stack[stack_dof] = 1.0
            stiffness.spring(ab.contact_stiffness_n_per_m, stack - cage_point)
            stiffness.spring(ab.stack_stiffness_n_per_m, stack)
            mass.entry(stack_dof, stack_dof, ab.stack_mass_kg)
            actuation[stack_dof, columns[actuator.name]] = ab.stack_stiffness_n_per_m * ab.n_d33_m_per_v
