"""Rotor spec files (TOML): schema, loading and validation.

A spec describes the rotor as an engineer would: materials, shaft sections in
order along the axis, disks, bearings, the active bearing, named sensors and
named unbalance planes. ``load_spec`` returns a validated :class:`RotorSpec`;
every problem is a :class:`SpecError` with one line naming the field and the
rule (``shaft[3].length_m must be > 0, got -0.1``). The schema is documented
in docs/rotor-model.md.

Positions: a disk, bearing or unbalance plane sits on a shaft node given by
``node`` (0-based, after subdivision) or by ``position_m`` (axial position,
which must coincide with a node to within 1 um).
"""

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

SENSOR_KINDS_AT_NODE = ("displacement", "eddy_current")
SENSOR_KINDS_AT_ACTUATOR = ("strain", "force")
DIRECTIONS = ("y", "z")
CHANNEL_NAME = re.compile(r"[A-Za-z0-9_]+")  # actuator and sensor names become column and CAN signal names


class SpecError(ValueError):
    """A rotor spec that breaks a rule; the message names the field and the rule."""


@dataclass(frozen=True)
class Material:
    name: str
    youngs_modulus_pa: float
    density_kg_m3: float
    poisson: float


@dataclass(frozen=True)
class ShaftElement:
    length_m: float
    outer_diameter_m: float
    inner_diameter_m: float
    material: Material


@dataclass(frozen=True)
class Disk:
    name: str
    node: int
    mass_kg: float
    polar_inertia_kgm2: float
    transverse_inertia_kgm2: float


@dataclass(frozen=True)
class Bearing:
    name: str
    node: int
    kyy: float
    kzz: float
    kyz: float = 0.0
    kzy: float = 0.0
    cyy: float = 0.0
    czz: float = 0.0
    cyz: float = 0.0
    czy: float = 0.0


@dataclass(frozen=True)
class StackElectrics:
    """Electrical model of one piezo stack and its amplifier.

    In a model spec this is the rig's *nominal* model (data sheet or
    identification): what self-sensing and the secondary path are designed
    from. In the simulator's plant spec it is the *true* behaviour the
    plant simulates. ``capacitance_f``: linear part; ``play_radii_v`` /
    ``play_weights_f``: Prandtl-Ishlinskii play operators (V, F) that make the
    charge-voltage loop hysteretic and its slope grow with amplitude;
    ``leak_conductance_s``: dielectric loss; ``amplifier_bandwidth_hz``:
    first-order lag of the voltage amplifier. ``fit_frequency_hz``: where the nominal model's
    ellipse table is fitted (a model spec's stacks: the frequency their permittivity was identified at;
    :func:`parse_spec` fills it from the spec's speed range where it is not stated; the plant ignores it).
    """

    capacitance_f: float
    play_radii_v: tuple
    play_weights_f: tuple
    leak_conductance_s: float
    amplifier_bandwidth_hz: float
    fit_frequency_hz: float | None = None
    fit_frequency_stated: bool = field(default=True, compare=False)  # False: the spec's speed range gave it

    def __post_init__(self):
        for name in ("capacitance_f", "amplifier_bandwidth_hz") + (("fit_frequency_hz",)
                                                                  if self.fit_frequency_hz is not None else ()):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise SpecError(f"{name} must be > 0, got {value!r}")
        leak = self.leak_conductance_s
        if isinstance(leak, bool) or not isinstance(leak, (int, float)) or not math.isfinite(leak) or leak < 0:
            raise SpecError(f"leak_conductance_s must be >= 0, got {leak!r}")
        radii, weights = tuple(self.play_radii_v), tuple(self.play_weights_f)
        if len(radii) != len(weights):
            raise SpecError("play_radii_v and play_weights_f must have the same length")
        for value in radii + weights:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise SpecError(f"play_radii_v and play_weights_f must be finite numbers, got {value!r}")
        if any(r <= 0 for r in radii):
            raise SpecError("play_radii_v must be > 0")
        if any(w < 0 for w in weights):
            raise SpecError("play_weights_f must be >= 0")
        object.__setattr__(self, "play_radii_v", tuple(float(r) for r in radii))
        object.__setattr__(self, "play_weights_f", tuple(float(w) for w in weights))


@dataclass(frozen=True)
class Actuator:
    """One piezo stack: acts on ``node`` of ``body`` (an active bearing's: a shaft node; a stack connection's:
    its ``from`` end) in ``direction`` ('y' or 'z')."""

    name: str
    node: int
    direction: str
    electrics: StackElectrics
    body: str = "rotor"


@dataclass(frozen=True)
class StackMechanics:
    """A piezo stack's mechanics: its stiffness and mass, the contact stiffness to what it pushes, its free
    elongation per volt (n d33) and the voltage it is preloaded at (the operating offset)."""

    stack_stiffness_n_per_m: float
    stack_mass_kg: float
    contact_stiffness_n_per_m: float
    n_d33_m_per_v: float
    offset_v: float


@dataclass(frozen=True)
class ActiveBearing:
    """An active bearing (thesis Fig 3.10): ball bearings at one or more planes on one rigid cage.

    Per plane and direction: ball bearing (rotor node - cage) and disc
    spring (cage - ground); where an actuator acts: contact (cage - stack
    mass) and stack (stack mass - ground, with the free elongation n d33 U
    as its actuation). With one plane the cage only translates (its tilt is
    not modelled); with more it translates and tilts about the middle of
    its outer planes (``cage_inertia_kgm2``).
    """

    name: str
    nodes: tuple
    actuators: tuple
    cage_mass_kg: float
    cage_inertia_kgm2: float
    ball_bearing_stiffness_n_per_m: float
    disc_spring_stiffness_n_per_m: float
    stack_stiffness_n_per_m: float
    stack_mass_kg: float
    contact_stiffness_n_per_m: float
    n_d33_m_per_v: float
    offset_v: float

    @property
    def stack(self):
        """The :class:`StackMechanics` every actuator of this bearing shares."""
        return StackMechanics(self.stack_stiffness_n_per_m, self.stack_mass_kg, self.contact_stiffness_n_per_m,
                              self.n_d33_m_per_v, self.offset_v)


@dataclass(frozen=True)
class Sensor:
    name: str
    kind: str
    node: int = -1
    direction: str = ""
    actuator: str = ""
    body: str = "rotor"  # displacement and eddy-current sensors: the body of ``node``
    noise_rms: float = None  # white noise's standard deviation in the sensor's unit (m; N for force); None: not stated
    line: tuple = None  # direction "line": the (y, z) unit it reads along (cos, sin of its angle_deg from +y)


ROTOR_BODY = "rotor"  # the name of the body [[shaft]] describes: the rotating one


@dataclass(frozen=True)
class StackConnection:
    """A piezo stack actuator as a connection of its own (``kind = "actuator"``), in ``direction`` (y, z, or
    ``line``: along ``angle_deg`` in the y-z plane, inclined ``inclination_deg`` out of it):

        from end --contact-- stack mass --stack, free elongation n d33 U-- to end (or ground)

    ``ends``: ((body, node), (body, node) or None for ground), as :class:`Connection`'s; the stack's
    mechanics ``stack`` and its ``actuator`` (name, electrics) are the connection's own.
    """

    ends: tuple
    direction: str
    stack: StackMechanics
    actuator: Actuator
    line: tuple = (1.0, 0.0)  # (y, z) of the unit the stack elongates along, times cos(its inclination)

    @property
    def name(self):
        return self.actuator.name


@dataclass(frozen=True)
class PointMass:
    """A lumped mass (and transverse inertia) on a node of a non-rotating beam body: no gyroscopic term."""

    node: int
    mass_kg: float
    transverse_inertia_kgm2: float = 0.0


@dataclass(frozen=True)
class Body:
    """A non-rotating body besides the rotor (a casing, a pedestal, an intermediate mass, a bearing cage).

    A *beam* body has ``elements`` (ShaftElement, in axial order: 4 DOF per node, y, slope_y, z, slope_z,
    as the shaft, without gyroscopics) and optional ``masses``; a *mass* body is one node of ``mass_kg``
    with 2 DOF (y, z); a *rigid* body is ``mass_kg`` and ``transverse_inertia_kgm2`` (about its centre, the
    middle of its outer points) with two or more ``points_m`` (axial positions, m), its nodes: 4 DOF (y,
    slope_y, z, slope_z of its centre), node i displaced y + (points_m[i] - centre) slope_y and likewise in z
    (an active bearing's cage, thesis Fig 3.10). ``nodes``: how many nodes (points) it has.
    """

    name: str
    elements: tuple = ()
    masses: tuple = ()
    mass_kg: float = 0.0
    points_m: tuple = ()
    transverse_inertia_kgm2: float = 0.0

    @property
    def is_mass(self):
        return not self.elements and not self.points_m

    @property
    def is_rigid(self):
        return bool(self.points_m)

    @property
    def nodes(self):
        if self.is_rigid:
            return len(self.points_m)
        return 1 if self.is_mass else len(self.elements) + 1

    @property
    def dofs_per_node(self):
        """DOF per node of a mass or beam body (a rigid body's nodes are points of its 4 DOF: :attr:`dofs`)."""
        if self.is_rigid:
            raise ValueError(f"rigid body {self.name!r} has no DOF per node: its points share its 4 DOF")
        return 2 if self.is_mass else 4

    @property
    def dofs(self):
        """How many DOF the body has."""
        return 4 if self.is_rigid else self.nodes * self.dofs_per_node

    @property
    def centre_m(self):
        """A rigid body's centre: the middle of its outer points (m)."""
        return 0.5 * (min(self.points_m) + max(self.points_m))


@dataclass(frozen=True)
class Connection:
    """A spring-damper between the lateral (y, z) displacements of two nodes, or of one node and ground.

    ``ends``: ((body, node), (body, node) or None for ground). Stiffness N/m and damping N s/m as in
    [[bearings]]: the force on the first end is -(K (q_a - q_b) + C (q_a' - q_b')).
    """

    name: str
    kind: str
    ends: tuple
    kyy: float
    kzz: float
    kyz: float = 0.0
    kzy: float = 0.0
    cyy: float = 0.0
    czz: float = 0.0
    cyz: float = 0.0
    czy: float = 0.0


@dataclass(frozen=True)
class UnbalancePlane:
    name: str
    node: int


@dataclass(frozen=True)
class StatedUnbalance:
    """A test unbalance the spec states (``[[test_unbalances]]``): what the sim carries when a run names none.

    ``plane``: an unbalance plane of the spec; ``gmm``: magnitude (g mm, >= 0); ``deg``: phase from +y in the
    direction of rotation.
    """

    plane: str
    gmm: float
    deg: float = 0.0

    def as_dict(self):
        """The ``[sim].unbalances`` entry of it."""
        return {"plane": self.plane, "gmm": self.gmm, "deg": self.deg}


# what a PPF filter is fed (rt.ppf_design's docstring): through the self-sensing chain, from the stack's strain
# gauge, or from a spec sensor per actuator ([ppf].sensors)
PPF_INPUTS = ("elongation", "compression", "gauge_elongation", "gauge_compression", "sensor")


@dataclass(frozen=True)
class PpfTuning:
    """The rig's PPF tuning (the ``[ppf]`` table): one filter of eq. A.1 per actuator.

    ``freq_hz`` (f_f), ``damping`` (zeta_f), ``gain_v_rad2_per_s2_m`` (g, V rad^2/s^2 per m of its input);
    ``input``: "elongation" (the self-sensed virtual displacement) or "compression" (that less the free
    stroke n d33 U of the measured voltage: the stack's elastic deformation, -F/k); "gauge_elongation" and
    "gauge_compression" the same read by the stack's strain gauge instead (no chain delay; through a 1 Hz
    high-pass, dsp.ppf.SENSOR_HIGHPASS_HZ; a strain gauge on every PPF actuator needed); "sensor": the spec
    sensor ``sensors`` names for each actuator ((actuator, sensor) pairs, every PPF actuator one), through the
    same high-pass (a displacement probe by the stack's line: PPF need not be collocated; a spec may state them
    with another input, for a [controller] override). Derived from the model by
    ``python tools/ppf_design.py SPEC`` (rt.ppf_design) or stated from a rig's own tuning.
    """

    freq_hz: float
    damping: float
    gain_v_rad2_per_s2_m: float
    input: str = "elongation"
    sensors: tuple = ()  # input "sensor": ((actuator, sensor name), ...) in the spec's actuator order


@dataclass(frozen=True)
class AdcModel:
    """The DAQ's converters, per channel kind: the physical value of one count and the centre of the range.

    A channel's value is ``centre + resolution * count`` with ``count`` a signed 16-bit integer
    (the wire formats' count), so its range is ``centre +- 32768 * resolution``. Stack voltages (and the commands
    the DAC sends) are centred on their actuator's ``offset_v``; currents and strains on 0; the encoder angle on
    pi (one turn); the speed on ``speed_centre_rpm``. The link drivers' wire codings and the compact recordings
    both follow it (docs/wire-formats.md, docs/loop.md). The sim delivers unquantised values; a recording of a
    sim run stores them at these resolutions.
    """

    voltage_resolution_v: float = 0.05  # +-1638 V about the offset
    current_resolution_a: float = 3e-5  # +-0.98 A
    angle_resolution_rad: float = 2 * math.pi / 65536  # one turn in 16 bits
    speed_resolution_rpm: float = 0.5
    speed_centre_rpm: float = 16384.0  # 0 .. 32767.5 rpm
    strain_resolution_m: float = 1e-9  # +-32.8 um
    displacement_resolution_m: float = 1e-8  # displacement and eddy-current probes: +-328 um
    force_resolution_n: float = 0.01  # force sensors: +-328 N


@dataclass(frozen=True)
class RigLimits:
    """The rig's stated physical limits (the ``[limits]`` table): what its sensors can plausibly read.

    Every field is optional (None: not stated, the ``[adc]`` coding alone bounds the channel).
    ``speed_min_rpm``..``speed_max_rpm``: the rig's operating speed range (the simulator refuses a speed
    program outside it, and a measured speed outside it faults the loop); ``voltage_min_v``..``voltage_max_v``:
    what the stack amplifiers can put out; ``current_max_a``: the largest stack current, either sign;
    ``displacement_max_m``: the largest stack elongation a reference sensor can read, either sign. The loop's
    plausible range of each channel is these limits intersected with its ADC coding (hil.plausibility).
    """

    speed_min_rpm: float | None = None
    speed_max_rpm: float | None = None
    voltage_min_v: float | None = None
    voltage_max_v: float | None = None
    current_max_a: float | None = None
    displacement_max_m: float | None = None

    def speed_range_rpm(self, adc):
        """(low, high) rpm the rig can run at: the stated range within what the speed channel can code."""
        low = adc.speed_centre_rpm - 32768 * adc.speed_resolution_rpm  # the bottom count: 0 rpm by default, a value
        high = adc.speed_centre_rpm + 32766.5 * adc.speed_resolution_rpm  # short of the top count: full scale
        if self.speed_min_rpm is not None:
            low = max(low, self.speed_min_rpm)
        if self.speed_max_rpm is not None:
            high = min(high, self.speed_max_rpm)
        return low, high


@dataclass(frozen=True)
class RotorSpec:
    name: str
    elements: tuple
    node_positions_m: tuple
    disks: tuple = ()
    bearings: tuple = ()
    active_bearings: tuple = ()
    sensors: tuple = ()
    unbalance_planes: tuple = ()
    test_unbalances: tuple = ()
    bodies: tuple = ()  # Body: the non-rotating bodies besides the rotor, in spec order
    connections: tuple = ()  # Connection
    stack_connections: tuple = ()  # StackConnection: actuators of their own, after the active bearings'.
    alpha_per_s: float = 0.0
    beta_s: float = 0.0
    adc: AdcModel = field(default_factory=AdcModel)
    limits: RigLimits = field(default_factory=RigLimits)
    ppf: PpfTuning | None = None  # the [ppf] table; None: not stated
    source: str = field(default="", compare=False)

    @property
    def node_count(self):
        return len(self.node_positions_m)

    @property
    def actuators(self):
        """Every actuator of every active bearing, then of every stack connection, in spec order (the order of
        every per-actuator column)."""
        return (tuple(a for bearing in self.active_bearings for a in bearing.actuators)
                + tuple(c.actuator for c in self.stack_connections))

    def stack_of(self, name):
        """The :class:`StackMechanics` of actuator ``name`` (its bearing's or its connection's)."""
        for connection in self.stack_connections:
            if connection.name == name:
                return connection.stack
        return self.bearing_of(name).stack

    def stack_connection_of(self, name):
        """The :class:`StackConnection` of actuator ``name``, or None when it belongs to an active bearing."""
        return next((c for c in self.stack_connections if c.name == name), None)

    @property
    def actuator_names(self):
        return tuple(a.name for a in self.actuators)

    def actuator(self, name):
        """The :class:`Actuator` called ``name`` (ValueError naming the actuators otherwise)."""
        for actuator in self.actuators:
            if actuator.name == name:
                return actuator
        raise ValueError(f"unknown actuator {name!r} (actuators: {', '.join(self.actuator_names) or 'none'})")

    def body(self, name):
        """The :class:`Body` called ``name`` (ValueError naming the bodies otherwise; the rotor is no Body)."""
        for body in self.bodies:
            if body.name == name:
                return body
        names = ", ".join((ROTOR_BODY,) + tuple(b.name for b in self.bodies))
        raise ValueError(f"unknown body {name!r} (bodies: {names})")

    def bearing_of(self, name):
        """The :class:`ActiveBearing` that holds actuator ``name`` (None for a stack connection's)."""
        for bearing in self.active_bearings:
            if any(a.name == name for a in bearing.actuators):
                return bearing
        self.actuator(name)  # raises, naming the actuators


class _Table:
    """A TOML table with its path, so every error can name the field."""

    def __init__(self, data, path):
        if not isinstance(data, dict):
            raise SpecError(f"{path} must be a table, got {type(data).__name__}")
        self.data = data
        self.path = path
        self.used = set()

    def _get(self, key, required):
        self.used.add(key)
        if key not in self.data:
            if required:
                raise SpecError(f"{self.path}.{key} is missing")
            return None
        return self.data[key]

    def number(self, key, rule="finite", default=None):
        value = self._get(key, default is None)
        if value is None:
            return float(default)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SpecError(f"{self.path}.{key} must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise SpecError(f"{self.path}.{key} must be finite, got {value!r}")
        if rule == "positive" and not value > 0:
            raise SpecError(f"{self.path}.{key} must be > 0, got {value:g}")
        if rule == "non-negative" and not value >= 0:
            raise SpecError(f"{self.path}.{key} must be >= 0, got {value:g}")
        return value

    def integer(self, key, default=None):
        value = self._get(key, default is None)
        if value is None:
            return default
        if isinstance(value, bool) or not isinstance(value, int):
            raise SpecError(f"{self.path}.{key} must be an integer, got {value!r}")
        return value

    def text(self, key, default=None, choices=None):
        value = self._get(key, default is None)
        if value is None:
            return default
        if not isinstance(value, str) or not value:
            raise SpecError(f"{self.path}.{key} must be a non-empty string, got {value!r}")
        if choices is not None and value not in choices:
            raise SpecError(f"{self.path}.{key} must be one of {', '.join(choices)}, got {value!r}")
        return value

    def channel_name(self, key):
        """A name that becomes part of column and CAN signal names: letters, digits and underscores."""
        value = self.text(key)
        if not CHANNEL_NAME.fullmatch(value):
            raise SpecError(f"{self.path}.{key} must be letters, digits and underscores only (it names columns and "
                            f"CAN signals), got {value!r}")
        return value

    def has(self, key):
        return key in self.data

    def finish(self):
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise SpecError(f"{self.path}: unknown field {unknown[0]!r}")


def _tables(data, key):
    value = data.get(key, [])
    if not isinstance(value, list):
        raise SpecError(f"{key} must be an array of tables ([[{key}]])")
    return [_Table(item, f"{key}[{index}]") for index, item in enumerate(value)]


def _unique(items, section):
    seen = set()
    for item in items:
        if item.name in seen:
            raise SpecError(f"{section}: duplicate name {item.name!r}")
        seen.add(item.name)


def _materials(data):
    raw = data.get("materials")
    if not isinstance(raw, dict) or not raw:
        raise SpecError("materials is missing: define at least one [materials.NAME] table")
    materials = {}
    for name, body in raw.items():
        table = _Table(body, f"materials.{name}")
        poisson = table.number("poisson", default=0.3)
        if not 0.0 <= poisson < 0.5:
            raise SpecError(f"materials.{name}.poisson must lie in [0, 0.5), got {poisson:g}")
        materials[name] = Material(
            name, table.number("youngs_modulus_pa", "positive"), table.number("density_kg_m3", "positive"), poisson
        )
        table.finish()
    return materials


def _shaft(data, materials):
    tables = _tables(data, "shaft")
    if not tables:
        raise SpecError("shaft is missing: define the shaft as [[shaft]] sections in axial order")
    elements = _beam_elements(tables, materials)
    positions = [0.0]
    for element in elements:
        positions.append(positions[-1] + element.length_m)
    return tuple(elements), tuple(positions)


def _beam_elements(tables, materials):
    """ShaftElements of beam sections in axial order (the [[shaft]] fields), each subdivided."""
    default_material = next(iter(materials)) if len(materials) == 1 else None
    elements = []
    for table in tables:
        length = table.number("length_m", "positive")
        outer = table.number("outer_diameter_m", "positive")
        inner = table.number("inner_diameter_m", "non-negative", default=0.0)
        if inner >= outer:
            raise SpecError(f"{table.path}.inner_diameter_m must be < outer_diameter_m, got {inner:g} >= {outer:g}")
        name = table.text("material", default=default_material or "")
        if not name:
            raise SpecError(f"{table.path}.material is missing (more than one material is defined)")
        if name not in materials:
            raise SpecError(f"{table.path}.material {name!r} is not defined in [materials]")
        count = table.integer("elements", default=1)
        if count < 1:
            raise SpecError(f"{table.path}.elements must be >= 1, got {count}")
        table.finish()
        elements.extend([ShaftElement(length / count, outer, inner, materials[name])] * count)
    return elements


def _node(table, positions):
    """The node of a located item, from ``node`` or ``position_m``."""
    if table.has("node") and table.has("position_m"):
        raise SpecError(f"{table.path}: give node or position_m, not both")
    last = len(positions) - 1
    if table.has("node"):
        node = table.integer("node")
        if not 0 <= node <= last:
            raise SpecError(f"{table.path}.node {node} is out of range 0..{last}")
        return node
    if not table.has("position_m"):
        raise SpecError(f"{table.path}.node is missing (or give position_m)")
    position = table.number("position_m")
    node = min(range(len(positions)), key=lambda n: abs(positions[n] - position))
    if abs(positions[node] - position) > 1e-6:
        raise SpecError(
            f"{table.path}.position_m {position:g} is not on a shaft node "
            f"(nearest node {node} at {positions[node]:g} m)"
        )
    return node


def _disks(data, positions, materials):
    disks = []
    for table in _tables(data, "disks"):
        name = table.text("name", default=table.path)
        node = _node(table, positions)
        if table.has("mass_kg"):
            mass = table.number("mass_kg", "positive")
            polar = table.number("polar_inertia_kgm2", "non-negative")
            transverse = table.number("transverse_inertia_kgm2", "non-negative")
        else:
            from hil.elements import disk_from_geometry

            outer = table.number("outer_diameter_m", "positive")
            inner = table.number("inner_diameter_m", "non-negative", default=0.0)
            width = table.number("width_m", "positive")
            material = table.text("material", default=next(iter(materials)) if len(materials) == 1 else "")
            if material not in materials:
                raise SpecError(f"{table.path}.material {material!r} is not defined in [materials]")
            if inner >= outer:
                raise SpecError(f"{table.path}.inner_diameter_m must be < outer_diameter_m")
            mass, polar, transverse = disk_from_geometry(outer, inner, width, materials[material].density_kg_m3)
        table.finish()
        disks.append(Disk(name, node, mass, polar, transverse))
    _unique(disks, "disks")
    return tuple(disks)


def _bearings(data, positions):
    bearings = []
    for table in _tables(data, "bearings"):
        name = table.text("name", default=table.path)
        node = _node(table, positions)
        values = {key: table.number(key, "non-negative") for key in ("kyy", "kzz")}
        for key in ("kyz", "kzy", "cyz", "czy"):
            values[key] = table.number(key, default=0.0)
        for key in ("cyy", "czz"):
            values[key] = table.number(key, "non-negative", default=0.0)
        table.finish()
        bearings.append(Bearing(name, node, **values))
    _unique(bearings, "bearings")
    return tuple(bearings)


ELECTRICS_FIELDS = ("capacitance_f", "play_radii_v", "play_weights_f", "leak_conductance_s", "amplifier_bandwidth_hz")
ELECTRICS_OPTIONAL = ("fit_frequency_hz",)


def _electrics(values, path, fit_frequency_hz):
    """A StackElectrics from a dict of its fields (every required field present; ``fit_frequency_hz`` where
    the dict states none); SpecError names ``path``."""
    known = ELECTRICS_FIELDS + ELECTRICS_OPTIONAL
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise SpecError(f"{path}: unknown field {unknown[0]!r} (fields: {', '.join(known)})")
    missing = [name for name in ELECTRICS_FIELDS if name not in values]
    if missing:
        raise SpecError(f"{path}.{missing[0]} is missing (give it there or in [stack_electrics], the nominal "
                        "electrical model of every stack)")
    for key in ("play_radii_v", "play_weights_f"):
        if not isinstance(values[key], (list, tuple)):
            raise SpecError(f"{path}.{key} must be an array, got {values[key]!r}")
    fit = values.get("fit_frequency_hz", fit_frequency_hz)
    if isinstance(fit, bool) or not isinstance(fit, (int, float)):
        raise SpecError(f"{path}.fit_frequency_hz must be a number, got {fit!r}")
    try:
        return StackElectrics(**{name: values[name] for name in ELECTRICS_FIELDS}, fit_frequency_hz=float(fit),
                              fit_frequency_stated="fit_frequency_hz" in values)
    except SpecError as error:
        raise SpecError(f"{path}.{error}") from None


def _actuators(bearing, nodes, default_electrics, positions, fit_frequency_hz):
    raw = bearing._get("actuators", True)
    if not isinstance(raw, list) or not raw:
        raise SpecError(f"{bearing.path}.actuators must list at least one actuator "
                        f"([[{bearing.path.split('[')[0]}.actuators]] tables)")
    actuators, places = [], set()
    for index, item in enumerate(raw):
        table = _Table(item, f"{bearing.path}.actuators[{index}]")
        name = table.channel_name("name")
        node = _node(table, positions)
        if node not in nodes:
            raise SpecError(f"{table.path}.node {node} is not a plane of this bearing (nodes {list(nodes)})")
        direction = table.text("direction", choices=DIRECTIONS)
        if (node, direction) in places:
            raise SpecError(f"{table.path}: a second actuator at node {node} direction {direction}")
        places.add((node, direction))
        own = table._get("electrics", False) or {}
        if not isinstance(own, dict):
            raise SpecError(f"{table.path}.electrics must be a table, got {own!r}")
        electrics = _electrics({**default_electrics, **own}, f"{table.path}.electrics", fit_frequency_hz)
        table.finish()
        actuators.append(Actuator(name, node, direction, electrics))
    return tuple(actuators)


def _active_bearings(data, positions, fit_frequency_hz):
    if "active_bearing" in data:
        raise SpecError("[active_bearing] is the old form: write it as [[active_bearings]] with a name and its "
                        "[[active_bearings.actuators]] (name, node, direction), see docs/rotor-model.md")
    default_electrics = data.get("stack_electrics", {})
    if not isinstance(default_electrics, dict):
        raise SpecError("stack_electrics must be a table")
    bearings = []
    last = len(positions) - 1
    for table in _tables(data, "active_bearings"):
        name = table.text("name", default=table.path)
        nodes = table._get("nodes", True)
        if not (isinstance(nodes, list) and nodes and all(isinstance(n, int) and not isinstance(n, bool) for n in nodes)):
            raise SpecError(f"{table.path}.nodes must be one or more integer shaft nodes (its planes), got {nodes!r}")
        for node in nodes:
            if not 0 <= node <= last:
                raise SpecError(f"{table.path}.nodes: node {node} is out of range 0..{last}")
        if len(set(nodes)) != len(nodes):
            raise SpecError(f"{table.path}.nodes must be different nodes, got {nodes!r}")
        inertia = table.number("cage_inertia_kgm2", "positive") if len(nodes) > 1 else \
            table.number("cage_inertia_kgm2", "non-negative", default=0.0)
        bearing = ActiveBearing(
            name=name,
            nodes=tuple(nodes),
            actuators=_actuators(table, nodes, default_electrics, positions, fit_frequency_hz),
            cage_mass_kg=table.number("cage_mass_kg", "positive"),
            cage_inertia_kgm2=inertia,
            ball_bearing_stiffness_n_per_m=table.number("ball_bearing_stiffness_n_per_m", "positive"),
            disc_spring_stiffness_n_per_m=table.number("disc_spring_stiffness_n_per_m", "non-negative"),
            stack_stiffness_n_per_m=table.number("stack_stiffness_n_per_m", "positive"),
            stack_mass_kg=table.number("stack_mass_kg", "positive"),
            contact_stiffness_n_per_m=table.number("contact_stiffness_n_per_m", "positive"),
            n_d33_m_per_v=table.number("n_d33_m_per_v", "positive"),
            offset_v=table.number("offset_v", "non-negative", default=500.0),
        )
        table.finish()
        bearings.append(bearing)
    _unique(bearings, "active_bearings")
    _unique([a for b in bearings for a in b.actuators], "actuators")
    planes = [node for b in bearings for node in b.nodes]
    if len(set(planes)) != len(planes):
        raise SpecError("active_bearings: two bearings share a shaft node")
    return tuple(bearings)


def _sensor_noise(table, kind):
    """A sensor's stated noise: ``noise_n`` (N rms) for a force sensor, ``noise_m`` (m rms) for the others; None
    where it states none. The other unit's key is refused naming the right one."""
    key, other = ("noise_n", "noise_m") if kind == "force" else ("noise_m", "noise_n")
    if table.has(other):
        raise SpecError(f"{table.path}.{other}: a {kind} sensor states its noise as {key} "
                        f"({'N' if key == 'noise_n' else 'm'} rms)")
    return table.number(key, "non-negative") if table.has(key) else None


def _sensors(data, positions, actuator_names, bodies=()):
    sensors = []
    body_nodes = {b.name: b.nodes for b in bodies}
    for table in _tables(data, "sensors"):
        name = table.channel_name("name")
        kind = table.text("kind", choices=SENSOR_KINDS_AT_NODE + SENSOR_KINDS_AT_ACTUATOR)
        if kind in SENSOR_KINDS_AT_NODE:
            body = table.text("body", default=ROTOR_BODY)
            if body == ROTOR_BODY:
                node = _node(table, positions)
            elif table.has("position_m"):
                raise SpecError(f"{table.path}.position_m is for the rotor's sensors: a sensor on body {body!r} "
                                "takes node")
            else:
                if body not in body_nodes:
                    raise SpecError(f"{table.path}.body: unknown body {body!r} "
                                    f"(bodies: {', '.join((ROTOR_BODY, *body_nodes))}){_cage_hint(body)}")
                node = table.integer("node")
                if not 0 <= node < body_nodes[body]:
                    raise SpecError(f"{table.path}.node {node} is out of range 0..{body_nodes[body] - 1} of {body!r}")
            direction = table.text("direction", choices=("y", "z", "line"))
            line = None
            if direction == "line":  # a probe at an angle (the 45 deg X-Y pair of a machine's bearing)
                angle = math.radians(table.number("angle_deg"))
                line = (math.cos(angle), math.sin(angle))
            elif table.has("angle_deg"):
                raise SpecError(f"{table.path}.angle_deg is for direction = \"line\" (this sensor reads along "
                                f"{direction})")
            sensor = Sensor(name, kind, node=node, direction=direction, body=body, noise_rms=_sensor_noise(table, kind),
                            line=line)
        else:
            if not actuator_names:
                raise SpecError(f"{table.path}: a {kind} sensor needs an actuator ([[active_bearings]], or a "
                                "[[connections]] of kind actuator)")
            actuator = table.text("actuator", choices=actuator_names)
            sensor = Sensor(name, kind, actuator=actuator, noise_rms=_sensor_noise(table, kind))
        table.finish()
        sensors.append(sensor)
    _unique(sensors, "sensors")
    return tuple(sensors)


def _planes(data, positions):
    planes = []
    for table in _tables(data, "unbalance_planes"):
        planes.append(UnbalancePlane(table.text("name"), _node(table, positions)))
        table.finish()
    _unique(planes, "unbalance_planes")
    return tuple(planes)


def _bodies(data, materials):
    """The [[bodies]]: each a beam ([[bodies.sections]] as [[shaft]], optional [[bodies.masses]]), a point
    mass (``mass_kg``) or a rigid body (``mass_kg``, ``transverse_inertia_kgm2``, ``points_m``), never
    rotating."""
    bodies = []
    for table in _tables(data, "bodies"):
        name = table.channel_name("name")
        if name in (ROTOR_BODY, "ground"):
            raise SpecError(f"{table.path}.name {name!r} is the {'rotor' if name == ROTOR_BODY else 'fixed frame'}'s "
                            "(a connection end): give the body another name")
        if table.has("rotating"):
            rotating = table._get("rotating", True)
            if rotating is not False:
                raise SpecError(f"{table.path}.rotating: only the rotor ([[shaft]]) turns; a second rotating body "
                                "(its own speed, a second spool) is not supported yet")
        sections = table._get("sections", False)
        has_mass = table.has("mass_kg")
        if (sections is None) == (not has_mass):
            raise SpecError(f"{table.path}: give either [[{table.path.split('[')[0]}.sections]] (a beam body) or "
                            "mass_kg (a point mass, or with points_m a rigid body), not both or neither")
        if has_mass and table.has("points_m"):
            body = _rigid_body(table, name)
        elif has_mass:
            if table.has("masses"):
                raise SpecError(f"{table.path}.masses: a point-mass body has no nodes to put masses on")
            if table.has("transverse_inertia_kgm2"):
                raise SpecError(f"{table.path}.transverse_inertia_kgm2 is for a rigid body: give it points_m (two "
                                "or more axial positions) or leave the inertia out (a point mass only translates)")
            body = Body(name, mass_kg=table.number("mass_kg", "positive"))
        else:
            if not isinstance(sections, list) or not sections:
                raise SpecError(f"{table.path}.sections must be one or more [[bodies.sections]] tables")
            elements = _beam_elements([_Table(item, f"{table.path}.sections[{i}]") for i, item in enumerate(sections)],
                                      materials)
            masses = []
            raw = table._get("masses", False) or []
            if not isinstance(raw, list):
                raise SpecError(f"{table.path}.masses must be [[bodies.masses]] tables")
            for index, item in enumerate(raw):
                mass = _Table(item, f"{table.path}.masses[{index}]")
                node = mass.integer("node")
                if not 0 <= node <= len(elements):
                    raise SpecError(f"{mass.path}.node {node} is out of range 0..{len(elements)}")
                masses.append(PointMass(node, mass.number("mass_kg", "positive"),
                                        mass.number("transverse_inertia_kgm2", "non-negative", default=0.0)))
                mass.finish()
            body = Body(name, elements=tuple(elements), masses=tuple(masses))
        table.finish()
        bodies.append(body)
    _unique(bodies, "bodies")
    return tuple(bodies)


def _cage_hint(body):
    """What to do when a spec names an active bearing's cage, which the model builds (hil.active_bearing)."""
    if not body.endswith(".cage"):
        return ""
    return ("; an active bearing's cage exists only in the model built from [[active_bearings]]: to put a sensor "
            "or a connection on it, write the bearing out as a rigid body and connections (docs/rotor-model.md)")


def _rigid_body(table, name):
    """A rigid body: ``mass_kg``, ``transverse_inertia_kgm2`` (> 0) and ``points_m``, two or more different
    axial positions (m), finite; its points are its nodes 0.. in the order listed."""
    points = table._get("points_m", True)
    if not (isinstance(points, list) and len(points) >= 2
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in points)):
        raise SpecError(f"{table.path}.points_m must be two or more finite axial positions (m), got {points!r} (a body "
                        "at one point is a point mass: mass_kg alone)")
    if len(set(points)) != len(points):
        raise SpecError(f"{table.path}.points_m must be different positions, got {points!r}")
    if table.has("masses"):
        raise SpecError(f"{table.path}.masses: a rigid body's mass is mass_kg and transverse_inertia_kgm2")
    if not table.has("transverse_inertia_kgm2"):
        raise SpecError(f"{table.path}.transverse_inertia_kgm2 is missing: a rigid body (points_m) tilts, give its "
                        "transverse inertia about its centre (kg m^2, > 0)")
    return Body(name, mass_kg=table.number("mass_kg", "positive"), points_m=tuple(float(x) for x in points),
                transverse_inertia_kgm2=table.number("transverse_inertia_kgm2", "positive"))


def _end(table, key, shaft_nodes, bodies, ground_allowed):
    """A connection end ``BODY:NODE`` (the rotor's nodes are ``rotor:N``) or ``ground``: (body, node) or None."""
    text = table.text(key)
    if text == "ground":
        if not ground_allowed:
            raise SpecError(f"{table.path}.{key}: ground is only an end for 'to'")
        return None
    body, _, node_text = text.rpartition(":")
    try:
        node = int(node_text)
    except ValueError:
        body = ""
    if not body:
        raise SpecError(f"{table.path}.{key} must be BODY:NODE (e.g. rotor:12, casing:0) or ground, got {text!r}")
    counts = {ROTOR_BODY: shaft_nodes, **{b.name: b.nodes for b in bodies}}
    if body not in counts:
        raise SpecError(f"{table.path}.{key}: unknown body {body!r} (bodies: {', '.join(counts)}){_cage_hint(body)}")
    if not 0 <= node < counts[body]:
        raise SpecError(f"{table.path}.{key}: node {node} is out of range 0..{counts[body] - 1} of {body!r}")
    return body, node


CONNECTION_KINDS = ("spring_damper", "sfd", "strut", "actuator")
STACK_FIELDS = ("stack_stiffness_n_per_m", "stack_mass_kg", "contact_stiffness_n_per_m", "n_d33_m_per_v")
SFD_GEOMETRY = ("viscosity_pa_s", "journal_radius_m", "land_length_m", "radial_clearance_m")


def _spring_damper(table):
    """The coefficients of a spring-damper connection: kyy, kzz (>= 0), the cross terms, cyy, czz (>= 0)."""
    values = {key: table.number(key, "non-negative") for key in ("kyy", "kzz")}
    for key in ("kyz", "kzy", "cyz", "czy"):
        values[key] = table.number(key, default=0.0)
    for key in ("cyy", "czz"):
        values[key] = table.number(key, "non-negative", default=0.0)
    return values


def _line(table):
    """(y, z) of a line of action projected on the y-z plane: (cos a, sin a) cos(beta) for ``angle_deg`` a from
    +y towards +z and ``inclination_deg`` beta out of the plane (ends at different axial positions; the model
    has no axial DOF, so only the lateral part of the line acts), |beta| < 90."""
    angle = math.radians(table.number("angle_deg"))
    inclination = table.number("inclination_deg", default=0.0)
    if not abs(inclination) < 90.0:
        raise SpecError(f"{table.path}.inclination_deg must lie in (-90, 90), got {inclination:g}")
    lateral = math.cos(math.radians(inclination))
    return lateral * math.cos(angle), lateral * math.sin(angle)


def _strut(table):
    """A spring-damper along a line of action (``stiffness_n_per_m``, ``damping_n_s_per_m`` default 0, the line
    of :func:`_line`): K = k l l^T and C = c l l^T in (y, z), l the line's lateral part."""
    k = table.number("stiffness_n_per_m", "non-negative")
    c = table.number("damping_n_s_per_m", "non-negative", default=0.0)
    ly, lz = _line(table)
    return {"kyy": k * ly * ly, "kzz": k * lz * lz, "kyz": k * ly * lz, "kzy": k * lz * ly,
            "cyy": c * ly * ly, "czz": c * lz * lz, "cyz": c * ly * lz, "czy": c * lz * ly}


def _sfd(table):
    """A linear, centred squeeze-film damper: its retainer's ``centring_stiffness_n_per_m`` (default 0) and its
    damping, given (``damping_n_s_per_m``) or from its geometry by short-bearing theory
    (:func:`hil.elements.sfd_damping_n_s_per_m`: viscosity, journal radius, land length, radial clearance,
    ``film`` full or half); isotropic, no cross coupling."""
    from hil.elements import SFD_FILMS, sfd_damping_n_s_per_m

    centring = table.number("centring_stiffness_n_per_m", "non-negative", default=0.0)
    given = table.has("damping_n_s_per_m")
    geometry = [key for key in SFD_GEOMETRY if table.has(key)]
    rule = f"an sfd states damping_n_s_per_m or its geometry ({', '.join(SFD_GEOMETRY)}; film full or half)"
    if given == bool(geometry):
        raise SpecError(f"{table.path}: {rule}, {'not both' if given else 'neither is given'}")
    missing = [key for key in SFD_GEOMETRY if key not in geometry]
    if geometry and missing:
        raise SpecError(f"{table.path}.{missing[0]} is missing ({rule})")
    if given:
        damping = table.number("damping_n_s_per_m", "non-negative")
    else:
        film = table.text("film", default="full", choices=tuple(SFD_FILMS))
        damping = sfd_damping_n_s_per_m(*(table.number(key, "positive") for key in SFD_GEOMETRY), film=film)
    return {"kyy": centring, "kzz": centring, "cyy": damping, "czz": damping}


def _stack_connection(table, ends, default_electrics, fit_frequency_hz):
    """A ``kind = "actuator"`` connection: its actuator's name (a channel name), direction, stack mechanics
    (offset_v default 500 V) and electrics (``electrics = {...}`` over [stack_electrics])."""
    name = table.channel_name("name")
    direction = table.text("direction", choices=DIRECTIONS + ("line",))
    line = {"y": (1.0, 0.0), "z": (0.0, 1.0)}.get(direction) or _line(table)
    values = {key: table.number(key, "positive") for key in STACK_FIELDS}
    offset = table.number("offset_v", "non-negative", default=500.0)
    own = table._get("electrics", False) or {}
    if not isinstance(own, dict):
        raise SpecError(f"{table.path}.electrics must be a table, got {own!r}")
    electrics = _electrics({**default_electrics, **own}, f"{table.path}.electrics", fit_frequency_hz)
    body, node = ends[0]
    return StackConnection(ends, direction, StackMechanics(**values, offset_v=offset),
                           Actuator(name, node, direction, electrics, body), line)


def _connections(data, shaft_nodes, bodies, fit_frequency_hz):
    """The [[connections]]: spring-dampers and SFDs (:class:`Connection`), and piezo stacks of their own
    (:class:`StackConnection`), each from a node of a body (``from``) to another's or ground (``to``)."""
    connections, stacks = [], []
    default_electrics = data.get("stack_electrics", {})
    for table in _tables(data, "connections"):
        kind = table.text("kind", default="spring_damper", choices=CONNECTION_KINDS)
        ends = (_end(table, "from", shaft_nodes, bodies, False), _end(table, "to", shaft_nodes, bodies, True))
        if ends[0] == ends[1]:
            raise SpecError(f"{table.path}: from and to are the same node")
        if kind == "actuator":
            stacks.append(_stack_connection(table, ends, default_electrics, fit_frequency_hz))
        else:
            name = table.text("name", default=table.path)
            values = {"sfd": _sfd, "strut": _strut}.get(kind, _spring_damper)(table)
            connections.append(Connection(name, kind, ends, **values))
        table.finish()
    _unique(connections, "connections")
    return tuple(connections), tuple(stacks)


def _test_unbalances(data, planes):
    """The ``[[test_unbalances]]`` tables: each on a plane of the spec, gmm >= 0, deg finite (default 0)."""
    names = [p.name for p in planes]
    stated = []
    for table in _tables(data, "test_unbalances"):
        plane = table.text("plane")
        if plane not in names:
            raise SpecError(f"{table.path}.plane {plane!r} is not an unbalance plane of the spec "
                            f"(planes: {', '.join(names) or 'none: add [[unbalance_planes]]'})")
        if any(u.plane == plane for u in stated):
            raise SpecError(f"{table.path}.plane {plane!r} has a test unbalance already: state one per plane")
        stated.append(StatedUnbalance(plane, table.number("gmm", "non-negative"), table.number("deg", default=0.0)))
        table.finish()
    return tuple(stated)


KNOWN_SECTIONS = {"rotor", "materials", "shaft", "disks", "bearings", "active_bearings", "active_bearing",
                  "stack_electrics", "sensors", "unbalance_planes", "test_unbalances", "damping", "adc", "limits",
                  "bodies", "connections", "ppf"}


def default_fit_frequency_hz(limits, adc):
    """Where a stack's nominal ellipse table is fitted when the spec states no ``fit_frequency_hz``: the 1X
    (Hz) at the middle of the speeds the rig turns at (:meth:`RigLimits.speed_range_rpm`, by magnitude: a range
    through 0, either way, counts from 0 to its larger end), where its diagnosis and FxLMS work."""
    low, high = limits.speed_range_rpm(adc)
    if low < 0.0 < high:
        low, high = 0.0, max(-low, high)
    return 0.5 * (abs(low) + abs(high)) / 60.0


def _ppf(data, actuator_names=(), sensors=()):
    """The [ppf] table (None where absent): freq_hz and damping > 0 (damping < 10), the gain finite and not 0,
    input one of PPF_INPUTS (default elongation); ``sensors`` a table actuator = "sensor name" of the spec's
    ``actuator_names`` and ``sensors``: what an input "sensor" reads (required with it; beside another input,
    kept for a [controller] ppf_input = "sensor" override)."""
    if "ppf" not in data:
        return None
    table = _Table(data["ppf"], "ppf")
    freq_hz = table.number("freq_hz", "positive")
    damping = table.number("damping", "positive")
    if not damping < 10.0:
        raise SpecError(f"ppf.damping must be < 10, got {damping:g}")
    gain = table.number("gain_v_rad2_per_s2_m")
    if gain == 0.0:
        raise SpecError("ppf.gain_v_rad2_per_s2_m must not be 0 (leave PPF off instead)")
    fed = table.text("input", default="elongation", choices=PPF_INPUTS)
    mapping = table._get("sensors", False)
    if fed == "sensor" and mapping is None:
        raise SpecError("ppf.input = \"sensor\" reads the sensors ppf.sensors names (actuator = \"sensor name\", "
                        "...): it is missing")
    pairs = ()
    if mapping is not None:  # with another input, kept for a [controller] ppf_input = "sensor" override
        if not isinstance(mapping, dict) or not mapping:
            raise SpecError(f"ppf.sensors must be a table of actuator = \"sensor name\", got {mapping!r}")
        names = {x.name for x in sensors}
        for actuator, sensor in mapping.items():
            if actuator not in actuator_names:
                raise SpecError(f"ppf.sensors.{actuator}: no such actuator (actuators: {', '.join(actuator_names)})")
            if not isinstance(sensor, str):
                raise SpecError(f"ppf.sensors.{actuator} must be a sensor's name, got {sensor!r}")
            if sensor not in names:
                raise SpecError(f"ppf.sensors.{actuator}: no sensor {sensor!r} in [[sensors]] "
                                f"({', '.join(sorted(names)) or 'none'})")
        pairs = tuple((a, mapping[a]) for a in actuator_names if a in mapping)
    tuning = PpfTuning(freq_hz, damping, gain, fed, pairs)
    table.finish()
    return tuning


def _adc(data):
    """The [adc] table (every field optional, defaults :class:`AdcModel`'s): resolutions > 0, centre finite."""
    table = _Table(data.get("adc", {}), "adc")
    default = AdcModel()
    values = {name: table.number(name, "finite" if name == "speed_centre_rpm" else "positive",
                                 default=getattr(default, name))
              for name in AdcModel.__dataclass_fields__}
    table.finish()
    return AdcModel(**values)


def _limits(data):
    """The [limits] table (every field optional): ranges with min < max, maxima > 0, all finite."""
    table = _Table(data.get("limits", {}), "limits")
    values = {}
    for name in RigLimits.__dataclass_fields__:
        if table.has(name):
            rule = "positive" if name.endswith("_max_a") or name.endswith("_max_m") else "finite"
            values[name] = table.number(name, rule)
    table.finish()
    for low, high in (("speed_min_rpm", "speed_max_rpm"), ("voltage_min_v", "voltage_max_v")):
        if low in values and high in values and not values[low] < values[high]:
            raise SpecError(f"limits.{low} must be < limits.{high}, got {values[low]:g} >= {values[high]:g}")
    if values.get("speed_max_rpm", 1.0) <= 0:
        raise SpecError(f"limits.speed_max_rpm must be > 0, got {values['speed_max_rpm']:g}")
    return RigLimits(**values)


def parse_spec(data, source="<spec>"):
    """Validate a spec already parsed from TOML (a dict); returns a :class:`RotorSpec`."""
    unknown = sorted(set(data) - KNOWN_SECTIONS)
    if unknown:
        raise SpecError(f"unknown section {unknown[0]!r} (known: {', '.join(sorted(KNOWN_SECTIONS))})")
    rotor = _Table(data.get("rotor", {}), "rotor")
    name = rotor.text("name", default=Path(source).stem)
    rotor.finish()
    materials = _materials(data)
    elements, positions = _shaft(data, materials)
    adc, limits = _adc(data), _limits(data)
    active_bearings = _active_bearings(data, positions, default_fit_frequency_hz(limits, adc))
    planes = _planes(data, positions)
    bodies = _bodies(data, materials)
    connections, stacks = _connections(data, len(positions), bodies, default_fit_frequency_hz(limits, adc))
    _unique([a for b in active_bearings for a in b.actuators] + [c.actuator for c in stacks], "actuators")
    actuator_names = tuple(a.name for b in active_bearings for a in b.actuators) + tuple(c.name for c in stacks)
    damping = _Table(data.get("damping", {}), "damping")
    alpha = damping.number("alpha_per_s", "non-negative", default=0.0)
    beta = damping.number("beta_s", "non-negative", default=0.0)
    damping.finish()
    sensors = _sensors(data, positions, actuator_names, bodies)
    connected = {end[0] for c in connections + stacks for end in c.ends if end is not None}
    for index, body in enumerate(bodies):
        if body.name not in connected:
            raise SpecError(f"bodies[{index}] {body.name!r} is connected to nothing: give it [[connections]] to the "
                            "rotor, another body or ground")
    return RotorSpec(
        name=name,
        elements=elements,
        node_positions_m=positions,
        disks=_disks(data, positions, materials),
        bearings=_bearings(data, positions),
        active_bearings=active_bearings,
        sensors=sensors,
        unbalance_planes=planes,
        test_unbalances=_test_unbalances(data, planes),
        bodies=bodies,
        connections=connections,
        stack_connections=stacks,
        alpha_per_s=alpha,
        beta_s=beta,
        adc=adc,
        limits=limits,
        ppf=_ppf(data, actuator_names, sensors),
        source=str(source),
    )


def read_document(path):
    """The TOML document of a spec file with its ``include`` resolved (SpecError naming the file on a problem).

    ``include = ["NAME", ...]``: spec files (a path relative to this file's folder, or a shipped preset's name)
    whose sections come first: an array of tables (``[[connections]]``, ``[[sensors]]``, ...) is the included
    files' entries then this file's, in order; a table (``[limits]``, ``[materials]``, ...) may be defined in
    one of them only. A family of rigs shares one description this way (the hp_rotor presets).
    """
    return read_document_origins(path)[0]


def read_document_origins(path, _including=(), _read_by=None):
    """(:func:`read_document`'s document, where each section came from: a file's name per table, (file,
    index in that file) per entry of an array of tables), for messages that name an entry by its file.

    A file the include tree reaches twice (a diamond, or one include listing it twice) is refused: its
    arrays would count twice."""
    from hil.presets import resolve_spec

    path = Path(path)
    if path.resolve() in _including:
        raise SpecError(f"{path}: includes itself (through {' -> '.join(p.name for p in _including)})")
    _read_by = {} if _read_by is None else _read_by
    includer = _including[-1].name if _including else None
    if path.resolve() in _read_by:
        raise SpecError(f"{path.name} is included twice (by {_read_by[path.resolve()]} and by {includer}): include it "
                        "once, where the files share it")
    _read_by[path.resolve()] = includer
    try:
        text = path.read_text()
    except OSError as error:
        raise SpecError(f"{path}: cannot read: {error.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise SpecError(f"{path}: not valid TOML: {error}") from None
    names = data.pop("include", [])
    if not isinstance(names, list) or not all(isinstance(n, str) and n for n in names):
        raise SpecError(f"{path}: include must be an array of spec names or paths, got {names!r}")
    merged, origin = {}, {}
    for name in names:
        candidate = path.parent / name
        try:
            included = candidate if candidate.exists() else resolve_spec(name)
        except FileNotFoundError as error:
            raise SpecError(f"{path}: include {name!r}: {str(error).strip(chr(34))}") from None
        _merge(merged, origin, *read_document_origins(included, _including + (path.resolve(),), _read_by))
    _merge(merged, origin, data, _own_origins(data, path))
    return merged, origin


@dataclass(frozen=True)
class _Origin:
    """Where a section of a merged spec document came from: the file that defined it first (``file``, a
    resolved path) and, for an array, the (file, index in that file) of every entry (``entries``)."""

    file: Path
    entries: tuple = None


def _own_origins(data, path):
    """Each of a file's sections' :class:`_Origin`: the file, and per entry of an array, (file, index)."""
    path = path.resolve()
    return {key: _Origin(path, tuple((path, index) for index in range(len(value))) if isinstance(value, list) else None)
            for key, value in data.items()}


def _merge(merged, origin, data, where):
    """Put ``data``'s sections into ``merged`` (``where``: their :class:`_Origin`): arrays appended, a table
    defined twice refused naming both files."""
    for key, value in data.items():
        if key not in merged:
            merged[key], origin[key] = value, where[key]
        elif isinstance(value, list) and isinstance(merged[key], list):
            merged[key] = merged[key] + value
            origin[key] = _Origin(origin[key].file, origin[key].entries + where[key].entries)
        else:
            raise SpecError(f"{where[key].file.name}: {key} is defined in {origin[key].file.name} already (an "
                            "included file's table is not overridden; arrays of tables add up)")


_ENTRY = re.compile(r"\b([a-z_]+)\[(\d+)\]")


def entry_origin(message, origins, path):
    """`` (connections[3] is hp_rotor_base.toml's connections[1])`` for the first array entry ``message`` names,
    unless it is the spec file ``path``'s own entry of that index; "" otherwise. The file is named relative to
    ``path``'s folder where it lies below it, else by its whole path."""
    found = _ENTRY.search(message)
    origin = origins.get(found.group(1)) if found else None
    index = int(found.group(2)) if found else 0
    if origin is None or origin.entries is None or index >= len(origin.entries):
        return ""
    path = Path(path).resolve()
    source, own = origin.entries[index]
    if (source, own) == (path, index):
        return ""
    try:
        shown = source.relative_to(path.parent)
    except ValueError:
        shown = source
    return f" ({found.group(0)} is {shown}'s {found.group(1)}[{own}])"


def read_spec(path):
    """Read and validate a TOML spec file (its ``include`` resolved, :func:`read_document`); SpecError names the
    file on any problem."""
    path = Path(path)
    data, origins = read_document_origins(path)
    try:
        return parse_spec(data, source=path)
    except SpecError as error:
        raise SpecError(f"{path}: {error}{entry_origin(str(error), origins, path)}") from None
