"""The real-time HIL plant: the FE rotor reduced to its modes, the piezo stacks, the sensors, stepped at 10 kHz.

Mechanics. The FE model (optionally perturbed, for model-mismatch studies)
is reduced to its undamped modes up to ``max_mode_hz`` (mass-normalised
shapes Phi), with a static correction for the truncated ones::

    eta'' + (Phi' D Phi + Omega(t) Phi' G0 Phi) eta' + Lambda eta = Phi' B u(t)
    y = C Phi eta + C R0 B u(t) - C R1 B u'(t)

with R0 = K^-1 - Phi Lambda^-1 Phi' the static flexibility of the truncated
modes and R1 = R0 D R0 its first-order damping term: without R1 the
collocated stack readings, which are mostly quasi-static stack compliance,
come out 4-13 % off near 350 Hz (the stiffness-proportional damping of the
stiff truncated modes is i w beta). Where the spec has connection damping
(squeeze-film dampers, mounts) the reduction also couples the truncated
modes to the kept ones through it and the gyroscopics (:mod:`hil.reduced`):
the step then takes u' and Omega u' as inputs and the outputs read eta'.

The gyroscopic term follows the speed, so a run-up is a linear
parameter-varying system. Inputs ``u``: every stack voltage about its
offset, and the rotating force of every unbalance U_i (kg m) at angle
psi_i = theta + phi_i for a varying speed::

    F_y = U (Omega^2 cos psi + Omega' sin psi),  F_z = U (Omega^2 sin psi - Omega' cos psi)

with the shaft angle theta integrated from the speed profile. All unbalances
turn together, so their sum is two fixed force patterns A and B weighted by
g_A = Omega^2 cos theta + Omega' sin theta and g_B = Omega^2 sin theta -
Omega' cos theta: actuators + 2 inputs in all, however many unbalances there are. One tick is
one classical Runge-Kutta step over the sample period, the command held and
passed through the amplifier's first-order lag (solved exactly within the
step). RK4 is stable for every kept mode (w T <= 1.6 at 2.5 kHz, limit 2.8).

Electrics (per stack, from its actuator's ``electrics`` in the plant's
spec). The charge is a *true* hysteresis richer than the
ellipse the reconstruction assumes: a rate-independent Prandtl-Ishlinskii
operator (a linear capacitance plus weighted play operators) plus dielectric
loss as a leakage conductance, plus the mechanical charge
``n d33 k_act x`` of the stack elongation x. The current sample is the mean
current over the last period (charge increment / T, an integrating
converter), plus white noise, an offset and a slow drift. Voltage, strain,
force and eddy-current readings carry white noise; the encoder gives the
wrapped shaft angle and a zero mark once per revolution.

Frames (one float64 row per tick): the sim frame of :mod:`hil.layout`
(time, speed, angle, zero mark, voltage and current per actuator, every
spec sensor with its noise, the noise-free stack elongation per actuator);
names in :attr:`Plant.channels`, positions in :attr:`Plant.layout`.
"""

import math
from collections import namedtuple
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from dsp._checks import finite_number, positive_number, real_array, require
from dsp.borrow import borrowed
from hil.noise import gaussian_pair, seed_state
from hil.layout import RigLayout
from hil.reduced import TRUNCATED_MODES, NoModeBelow, Perturbation, ReducedModel
from hil.rk4_stability import check_rk4_stable
from hil.rotor import GMM_TO_KGM, RPM_TO_RAD_S, RotorModel
from hil.stack_stroke import STACK_FORCES  # what drives a stack's force; "charge": the leakage's charge strains nothing


@dataclass(frozen=True)
class SpeedProfile:
    """Piecewise-linear speed: ``times_s`` (non-decreasing, from 0) and ``speeds_rpm``; held after the end.

    Equal consecutive times make a step.
    """

    times_s: tuple
    speeds_rpm: tuple

    def __post_init__(self):
        times = real_array(self.times_s, "times_s", ndim=1)
        speeds = real_array(self.speeds_rpm, "speeds_rpm", ndim=1)
        require(times.shape == speeds.shape, "times_s and speeds_rpm must have the same length")
        require(times[0] == 0.0, f"times_s must start at 0, got {times[0]:g}")
        require(bool(np.all(np.diff(times) >= 0.0)), "times_s must be non-decreasing")
        require(bool(np.all(speeds >= 0.0)), "speeds_rpm must be >= 0")
        object.__setattr__(self, "times_s", tuple(times))
        object.__setattr__(self, "speeds_rpm", tuple(speeds))

    @classmethod
    def constant(cls, speed_rpm):
        return cls((0.0,), (float(speed_rpm),))

    @classmethod
    def ramp(cls, start_rpm, end_rpm, duration_s, hold_s=0.0):
        """Hold ``start_rpm`` for ``hold_s``, then ramp linearly to ``end_rpm`` in ``duration_s``."""
        positive_number(duration_s, "duration_s")
        times = (0.0, float(hold_s), float(hold_s) + float(duration_s)) if hold_s > 0 else (0.0, float(duration_s))
        speeds = (start_rpm, start_rpm, end_rpm) if hold_s > 0 else (start_rpm, end_rpm)
        return cls(times, tuple(float(s) for s in speeds))

    @classmethod
    def steps(cls, steps):
        """``[(time_s, speed_rpm), ...]`` with the first at time 0: jumps to each speed at its time."""
        steps = list(steps)
        require(len(steps) >= 1 and steps[0][0] == 0.0, "steps must start with (0.0, speed_rpm)")
        times, speeds = [], []
        for index, (time_s, speed) in enumerate(steps):
            if index:
                times.append(float(time_s))
                speeds.append(speeds[-1])
            times.append(float(time_s))
            speeds.append(float(speed))
        return cls(tuple(times), tuple(speeds))

    def kernel_table(self):
        """(2, k) [times_s, speeds rad/s]."""
        return np.ascontiguousarray(np.vstack([self.times_s, np.asarray(self.speeds_rpm) * RPM_TO_RAD_S]))


@dataclass(frozen=True)
class Unbalance:
    """An unbalance on a named plane of the spec, or on any shaft node as ``"node:N"``.

    Magnitude in g mm, phase in deg from +y in the direction of rotation
    (relative to the encoder zero mark).
    """

    plane: str
    unbalance_gmm: float
    phase_deg: float = 0.0

    def __post_init__(self):
        require(finite_number(self.unbalance_gmm, "unbalance_gmm") >= 0.0, "unbalance_gmm must be >= 0")
        finite_number(self.phase_deg, "phase_deg")


STABLE_MODE_FRACTION = 0.4  # highest mode kept, as a fraction of the step rate (RK4 limit: 2.8 / 2 pi = 0.45)


def default_max_mode_hz(rate_hz):
    """Modes kept by default at a step rate: up to 2.5 kHz, fewer where the rate cannot step them."""
    return min(2500.0, STABLE_MODE_FRACTION * rate_hz)


@dataclass(frozen=True)
class SensorNoise:
    """White-noise standard deviations and the current's offset and drift; a spec sensor's noise by its kind
    (``strain_m``, ``force_n``, ``displacement_m`` for displacement and eddy-current probes) unless it states
    its own (``noise_m`` / ``noise_n`` in [[sensors]]) and ``stated`` holds."""

    voltage_v: float = 0.05
    current_a: float = 2.0e-5
    current_offset_a: float = 2.0e-3
    current_drift_a: float = 1.0e-3
    current_drift_hz: float = 0.2
    strain_m: float = 2.0e-9
    force_n: float = 0.2
    displacement_m: float = 1.0e-7
    stated: bool = True  # a spec sensor that states its noise (hil.spec.Sensor.noise_rms) takes that instead of its kind's
    sensor_scale: float = 1.0  # every spec sensor's noise (stated or its kind's) times this; the stacks' unchanged

    def __post_init__(self):
        for name in ("voltage_v", "current_a", "current_drift_a", "strain_m", "force_n", "displacement_m",
                     "sensor_scale"):
            require(finite_number(getattr(self, name), name) >= 0.0, f"{name} must be >= 0")
        finite_number(self.current_offset_a, "current_offset_a")
        require(finite_number(self.current_drift_hz, "current_drift_hz") >= 0.0, "current_drift_hz must be >= 0")

    @classmethod
    def none(cls):
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, stated=False)


@dataclass(frozen=True)
class PlantConfig:
    """The simulated rig: ``rotor`` built from the plant's spec (its actuators' ``electrics`` are the true
    stacks), the speed profile, the unbalances, sensor noise, a perturbation of the mechanics, the seed."""

    rotor: RotorModel
    speed: SpeedProfile = field(default_factory=lambda: SpeedProfile.constant(0.0))
    unbalances: tuple = ()
    noise: SensorNoise = field(default_factory=SensorNoise)
    perturb: Perturbation = field(default_factory=Perturbation)
    seed: int = 0
    rate_hz: float = 10_000.0
    max_mode_hz: float = 2500.0
    residual_unbalances: tuple = ()
    truncated_modes: str = "auto"  # hil.reduced.TRUNCATED_MODES: auto | static | coupled
    stack_force: str = "voltage"  # STACK_FORCES: what drives the stacks' force

    def __post_init__(self):
        require(isinstance(self.rotor, RotorModel), "rotor must be a RotorModel")
        require(bool(self.rotor.actuator_names), "the plant needs a rotor with actuators ([[active_bearings]] or "
                "[[connections]] of kind actuator)")
        positive_number(self.rate_hz, "rate_hz")
        positive_number(self.max_mode_hz, "max_mode_hz")
        require(self.stack_force in STACK_FORCES,
                f"stack_force must be one of {', '.join(STACK_FORCES)}, got {self.stack_force!r}")
        require(self.truncated_modes in TRUNCATED_MODES,
                f"truncated_modes must be one of {', '.join(TRUNCATED_MODES)}, got {self.truncated_modes!r}")
        # RK4 is stable for an undamped mode while omega h < 2.8: keep a margin below that.
        require(self.max_mode_hz <= STABLE_MODE_FRACTION * self.rate_hz,
                f"max_mode_hz must be <= {STABLE_MODE_FRACTION:g} x rate_hz = {STABLE_MODE_FRACTION * self.rate_hz:g} Hz "
                f"(the RK4 step is unstable above), got {self.max_mode_hz:g}: lower it or raise the rate")
        for item in tuple(self.unbalances) + tuple(self.residual_unbalances):
            require(isinstance(item, Unbalance), "unbalances must be Unbalance items")
            self.node_of(item.plane)

    def node_of(self, plane):
        """Shaft node of a plane name or 'node:N' (ValueError naming the planes otherwise)."""
        if plane.startswith("node:"):
            try:
                node = int(plane[5:])
                self.rotor.dof(node, "y")
            except ValueError:
                raise ValueError(f"unbalance {plane!r}: node must be an integer in 0..{self.rotor.shaft_nodes - 1}") from None
            return node
        planes = {p.name: p.node for p in self.rotor.spec.unbalance_planes}
        require(plane in planes, f"unbalance plane {plane!r} is not in the spec (planes: {', '.join(sorted(planes))}; "
                                 "or node:N)")
        return planes[plane]


def residual_unbalance(rotor, total_gmm, seed=0, nodes=None):
    """A random residual unbalance distributed over shaft nodes (default: all), summing to ~``total_gmm``.

    Each node gets an equal share of the magnitude budget at a random phase,
    as manufacturing leaves it; returns a tuple of :class:`Unbalance`.
    """
    require(finite_number(total_gmm, "total_gmm") >= 0.0, "total_gmm must be >= 0")
    nodes = list(range(rotor.shaft_nodes)) if nodes is None else list(nodes)
    rng = np.random.default_rng(seed)
    share = total_gmm / max(len(nodes), 1)
    return tuple(Unbalance(f"node:{n}", share * rng.uniform(0.5, 1.5), rng.uniform(-180.0, 180.0)) for n in nodes)


# Per-actuator columns of PlantKernel.stacks (one declaration, one position per name).
STACK_FIELDS = ("lag_tau_s", "lag_start", "lag_half", "lag_full", "offset_v", "capacitance_f", "leak_conductance_s",
                "charge_gain_c_per_m", "force_from_charge")
ST_TAU, ST_LAG_START, ST_LAG_HALF, ST_LAG_FULL, ST_OFFSET, ST_CAPACITANCE, ST_LEAK, ST_CHARGE_GAIN, \
    ST_FORCE_FROM_CHARGE = range(len(STACK_FIELDS))

PlantKernel = namedtuple("PlantKernel", (
    "modal_stiffness modal_damping modal_gyroscopic modal_input modal_output residual residual_rate profile "
    "play_radii_v play_weights_f noise_std stacks period_s current_offset_a current_drift_a current_drift_rad_s "
    "fused_speeds fused frame"))
PlantKernel.__doc__ = """Everything :func:`plant_step` reads, built once per run by :class:`Plant`.

Modal model (m modes, r mechanical outputs, k = actuators + 2 inputs):
``modal_stiffness`` (m,) rad^2/s^2, ``modal_damping`` and ``modal_gyroscopic``
(m, m), ``modal_input`` (m, k), ``modal_output`` (r, m), ``residual`` and
``residual_rate`` (r, k) the static correction and its damping term; with the
truncated modes' coupling (:class:`hil.reduced.ReducedModel`, ``coupled``)
``modal_input`` is (m, 3 k), the columns of [u, u', Omega u'], and
``modal_output`` (r, 3 m), the columns of [eta, eta', Omega eta'];
``profile`` (2, p) [times s, speeds rad/s]. Per actuator: ``stacks``
(actuators, len(STACK_FIELDS)), columns ``ST_*``: the amplifier's time
constant and its decay at the step's start (1), over half and over a whole
step, the offset (V), the linear capacitance (F), the leakage conductance
(S), the charge per metre of elongation (n d33 k_act, C/m) and 1 where the force follows the stack's
polarisation charge (``stack_force = "charge"``), 0 where it follows the voltage; the play
operators ``play_radii_v`` / ``play_weights_f`` (actuators, plays);
``noise_std`` (frame width,) per channel; scalars ``period_s``, the
current's ``current_offset_a``, ``current_drift_a`` and
``current_drift_rad_s``; ``fused_speeds`` (S,) rad/s, the speeds the
profile holds (a constant speed, steps, the hold after a ramp), and ``fused``
(S, 2 modes + 3 k, 2 modes; 3 x 3 k where the reduction couples) the step at each of them as one matrix
(:func:`fused_rk4`): a step that starts at one of those speeds with a zero
slope is one matrix-vector product, a step within a ramp the four stages
(both take the speed and slope at the step's start, so a step in which a
ramp begins or a jump falls is the same either way);
``frame``: the :class:`hil.layout.FrameIndex` it writes. (The per-actuator values share one array: each array a compiled
kernel takes out of a tuple costs it a reference count per call.) The six
matrices (damping, gyroscopic, input, output, residual, residual_rate) are stored column-major (Fortran order): the step forms each
matrix-vector product column by column, ``out[:] += M[:, j] * x[j]``, which
the compiler vectorises over contiguous columns while every output element
is summed in the same order as a row-by-row dot product (so the results are
bit for bit those of the row form)."""

PlantKernelState = namedtuple("PlantKernelState", "modal electric clock rng stages inputs damping_now")
PlantKernelState.__doc__ = """modal (2, modes) [eta, eta']; electric (actuators, 3 + plays) per stack
[U, q_leak, q_prev, plays...]; clock (7,) [t_s, angle_rad (unwrapped within a turn), drift phase, the
speed (rad/s) ``damping_now`` was formed for (NaN: not yet), the angle the last step ended on unless it
wrapped (NaN otherwise), its cosine and sine (the next step starts there: one sincos a tick saved)]; rng (2,) uint64; scratch the step
overwrites, allocated once so that a tick allocates nothing: stages (6, modes) [k1, k2, k3, k4, eta and
eta' of a stage], inputs (6, k or 3 k: the width of ``modal_input``) [command held, voltage at the step's
start, u at the step's start, middle and end (with u' and Omega u' after it where the reduction couples),
u' at its end],
damping_now (modes, modes) column-major: modal damping + speed x modal gyroscopic, formed by the
four-stage step whenever its speed changes (the fused step, at a held speed, needs none)."""


def held_speeds_rad_s(profile):
    """(S,) the distinct speeds (rad/s) a profile table (2, p) holds over a stretch of time or after its end.

    Exactly the values :func:`_speed` returns with a zero slope there, so the step finds them by equality.
    """
    times, speeds = profile
    held = {float(speeds[-1])}
    for k in range(1, times.shape[0]):
        if times[k] > times[k - 1] and speeds[k] == speeds[k - 1]:
            held.add(float(speeds[k - 1]))
    return np.array(sorted(held))


@njit(cache=True, nogil=True)
def _lag_factors(period_s, stacks):
    """The amplifier lag's decay over half and a whole step, per actuator (computed as the kernel would)."""
    for a in range(stacks.shape[0]):
        stacks[a, ST_LAG_START] = 1.0
        stacks[a, ST_LAG_HALF] = np.exp(-0.5 * period_s / stacks[a, ST_TAU])
        stacks[a, ST_LAG_FULL] = np.exp(-period_s / stacks[a, ST_TAU])


class Plant:
    """A built plant: kernel arrays, channel names, state; :meth:`run` steps it over commands."""

    def __init__(self, config):
        self.config = config
        rotor = config.rotor
        spec = rotor.spec
        self.layout = RigLayout.from_spec(spec)
        actuators = spec.actuators
        try:
            reduced = ReducedModel(rotor, config.max_mode_hz, config.perturb, config.truncated_modes)
        except NoModeBelow as error:
            above_hz = math.ceil(error.lowest_hz * 10.0) / 10.0  # printed rounded up, so that it works as given
            raise ValueError(f"{error}, which a rate of at least {math.ceil(above_hz / STABLE_MODE_FRACTION):d} Hz "
                             f"can step with max_mode_hz >= {above_hz:.1f} Hz (max_mode_hz <= "
                             f"{STABLE_MODE_FRACTION:g} x rate_hz)") from None
        highest_hz = float(reduced.mode_frequencies_hz.max())
        if highest_hz > STABLE_MODE_FRACTION * config.rate_hz:  # the coupled coordinates sit above their modes
            raise ValueError(f"the coupled reduction of {spec.name!r} puts its highest kept mode at {highest_hz:.6g} Hz, "
                             f"above {STABLE_MODE_FRACTION:g} x rate_hz = {STABLE_MODE_FRACTION * config.rate_hz:.6g} Hz "
                             f"that the RK4 step takes: lower max_mode_hz (now {config.max_mode_hz:g} Hz) or raise "
                             "the rate")
        self.reduced, self._rotor = reduced, rotor
        values = reduced.values
        self.mode_frequencies_hz = reduced.mode_frequencies_hz

        # Inputs: every stack voltage, then two rotating force patterns A and B
        # (N per kg m of the configured unbalances): F(t) = g_A(t) A + g_B(t) B with
        # g_A = Omega^2 cos theta + Omega' sin theta, g_B = Omega^2 sin theta - Omega' cos theta.
        pattern_a = np.zeros(rotor.n_dof)
        pattern_b = np.zeros(rotor.n_dof)
        for item in tuple(config.unbalances) + tuple(config.residual_unbalances):
            node = config.node_of(item.plane)
            phasor = item.unbalance_gmm * GMM_TO_KGM * np.exp(1j * np.radians(item.phase_deg))
            y, z = rotor.dof(node, "y"), rotor.dof(node, "z")
            pattern_a[y] += phasor.real
            pattern_a[z] += phasor.imag
            pattern_b[y] -= phasor.imag
            pattern_b[z] += phasor.real
        names = self.layout.actuators
        inputs = np.column_stack([rotor.actuator_input(a) for a in names] + [pattern_a, pattern_b])
        self.modal_damping = reduced.modal_damping
        modal_stiffness = np.ascontiguousarray(values)
        modal_input, residual, residual_rate = reduced.reduce_inputs(inputs)
        modal_output = reduced.modal_output
        if reduced.coupled:  # the stage inputs become [u, u', Omega u'], the outputs read [eta, eta', Omega eta']
            modal_input = np.hstack([modal_input, *reduced.reduce_input_rates(inputs)])
            modal_output = np.hstack([modal_output, reduced.modal_output_rate, reduced.modal_output_rate_gyroscopic])

        noise = config.noise
        stacks_mechanics = [spec.stack_of(a.name) for a in actuators]
        plays = max(len(a.electrics.play_radii_v) for a in actuators)
        radii = np.ones((len(actuators), plays))  # unused plays: radius 1 V, weight 0 (they add nothing)
        weights = np.zeros((len(actuators), plays))
        for k, actuator in enumerate(actuators):
            count = len(actuator.electrics.play_radii_v)
            radii[k, :count] = actuator.electrics.play_radii_v
            weights[k, :count] = actuator.electrics.play_weights_f
        period_s = 1.0 / config.rate_hz
        stacks = np.zeros((len(actuators), len(STACK_FIELDS)))
        stacks[:, ST_TAU] = [1.0 / (2 * np.pi * a.electrics.amplifier_bandwidth_hz) for a in actuators]
        stacks[:, ST_OFFSET] = [b.offset_v for b in stacks_mechanics]
        stacks[:, ST_CAPACITANCE] = [a.electrics.capacitance_f for a in actuators]
        stacks[:, ST_LEAK] = [a.electrics.leak_conductance_s for a in actuators]
        stacks[:, ST_CHARGE_GAIN] = [b.n_d33_m_per_v * b.stack_stiffness_n_per_m for b in stacks_mechanics]
        stacks[:, ST_FORCE_FROM_CHARGE] = 1.0 if config.stack_force == "charge" else 0.0
        _lag_factors(period_s, stacks)
        sigma = {"displacement": noise.displacement_m, "eddy_current": noise.displacement_m,
                 "strain": noise.strain_m, "force": noise.force_n}
        n = len(actuators)
        noise_std = np.array([0.0] * 4 + [noise.voltage_v] * n + [noise.current_a] * n
                             + [noise.sensor_scale * (s.noise_rms if noise.stated and s.noise_rms is not None
                                                      else sigma[s.kind]) for s in spec.sensors] + [0.0] * n)
        profile = config.speed.kernel_table()
        # every speed the profile passes: its breakpoints and 16 steps across its range
        reached = np.concatenate([profile[1], np.linspace(profile[1].min(), profile[1].max(), 17)])
        check_rk4_stable(reduced, reached, config.rate_hz)
        held_speeds = held_speeds_rad_s(profile)
        damping_f = np.asfortranarray(self.modal_damping)
        gyroscopic_f = np.asfortranarray(reduced.modal_gyroscopic)
        input_f = np.asfortranarray(modal_input)
        fused = np.zeros((held_speeds.shape[0], 2 * values.shape[0] + 3 * modal_input.shape[1], 2 * values.shape[0]))
        for entry, omega in enumerate(held_speeds):
            fused[entry] = fused_rk4(modal_stiffness, damping_f, gyroscopic_f, input_f, float(omega), period_s)
        self.kernel = PlantKernel(
            modal_stiffness=modal_stiffness, modal_damping=damping_f, modal_gyroscopic=gyroscopic_f, modal_input=input_f,
            modal_output=np.asfortranarray(modal_output), residual=np.asfortranarray(residual),
            residual_rate=np.asfortranarray(residual_rate),
            profile=profile,
            play_radii_v=np.ascontiguousarray(radii), play_weights_f=np.ascontiguousarray(weights),
            noise_std=noise_std, stacks=stacks, period_s=period_s, current_offset_a=float(noise.current_offset_a),
            current_drift_a=float(noise.current_drift_a), current_drift_rad_s=2 * np.pi * noise.current_drift_hz,
            fused_speeds=held_speeds, fused=fused, frame=self.layout.frame,
        )
        self.channels = list(self.layout.frame_channels)
        self.noise_std = noise_std
        self.state = self.make_state()

    @property
    def modes_kept(self):
        return self.kernel.modal_stiffness.shape[0]

    @property
    def offset_v(self):
        """(actuators,) the stacks' operating offsets, V."""
        return self.kernel.stacks[:, ST_OFFSET].copy()

    def channel(self, name):
        """Column index of a channel name (ValueError naming the channels otherwise)."""
        return self.layout.frame_column(name)

    def make_state(self):
        """Fresh state at rest, t = 0, stacks at their offset voltage, noise seeded from config.seed."""
        k = self.kernel
        modes = k.modal_stiffness.shape[0]
        phase = 2 * np.pi * ((self.config.seed * 0.6180339887498949) % 1.0)  # drift phase, from the seed
        n = k.stacks.shape[0]
        return PlantKernelState(
            modal=np.zeros((2, modes)),
            electric=np.concatenate([k.stacks[:, ST_OFFSET, None], np.zeros((n, 2 + k.play_radii_v.shape[1]))], axis=1),
            clock=np.array([0.0, 0.0, phase, np.nan, np.nan, 1.0, 0.0]),
            rng=seed_state(self.config.seed),
            stages=np.zeros((6, modes)),
            inputs=np.zeros((6, k.modal_input.shape[1])),
            damping_now=np.zeros((modes, modes), order="F"),
        )

    def input_vector(self, name):
        """Force pattern (n_dof,) of 'voltage:ACTUATOR' (N per V) or 'force:N:y|z' / 'unbalance:PLANE:y|z' (unit force)."""
        kind, _, rest = name.partition(":")
        if kind == "voltage" and rest in self.layout.actuators:
            return self._rotor.actuator_input(rest)
        place, _, direction = rest.rpartition(":")
        if kind in ("unbalance", "force") and direction in ("y", "z"):
            node = self.config.node_of(place) if kind == "unbalance" else int(place)
            vector = np.zeros(self._rotor.n_dof)
            vector[self._rotor.dof(node, direction)] = 1.0
            return vector
        raise ValueError(f"unknown plant input {name!r} (voltage:{'|'.join(self.layout.actuators)}, force:N:y|z "
                         "or unbalance:PLANE:y|z)")

    def reduced_frf(self, input_name, channel, freq_hz, speed_rpm=0.0):
        """FRF of the reduced model (modes + damped static correction) from an input to a sensor channel.

        Compare with :meth:`hil.rotor.RotorModel.frf` to see what the modal truncation costs.
        """
        row = self.channel(channel) - self.kernel.frame.sensors
        require(0 <= row < self.kernel.modal_output.shape[0], f"channel {channel!r} is not a mechanical output")
        return self.reduced.frf(self.input_vector(input_name)[:, None], freq_hz, speed_rpm)[:, row, 0]

    def run(self, commands_v, state=None):
        """Step once per row of ``commands_v`` (n, actuators) absolute stack voltages; returns frames (n, channels)."""
        commands = real_array(commands_v, "commands_v", ndim=2, finite=False)
        n = self.layout.n_actuators
        require(commands.shape[1] == n, f"commands_v must have shape (n, {n}), got {commands.shape}")
        state = self.state if state is None else state
        frames = np.empty((commands.shape[0], len(self.channels)))
        plant_run(self.kernel, state, commands, frames)
        return frames

    def run_constant(self, ticks, voltage_v=None):
        """``ticks`` steps with every stack at ``voltage_v`` (default: its offset)."""
        level = self.offset_v if voltage_v is None else np.full(self.layout.n_actuators, float(voltage_v))
        return self.run(np.tile(level, (int(ticks), 1)))


@njit(cache=True, nogil=True)
def _speed(profile, time_s):
    """(Omega rad/s, dOmega/dt) of the piecewise-linear profile at ``time_s``."""
    last = profile.shape[1] - 1
    if time_s >= profile[0, last]:
        return profile[1, last], 0.0
    upper = 1
    while profile[0, upper] <= time_s:
        upper += 1
    span = profile[0, upper] - profile[0, upper - 1]
    slope = (profile[1, upper] - profile[1, upper - 1]) / span
    return profile[1, upper - 1] + slope * (time_s - profile[0, upper - 1]), slope


@njit(cache=True, nogil=True)
def _inputs(stacks, lag, command, voltage0, omega, alpha, cos_t, sin_t, u):
    """Input vector u (actuators + 2,) at one instant: stack voltages about their offsets, then g_A, g_B.

    ``lag``: the ``stacks`` column of the amplifier's remaining step response at this instant; ``command``
    and ``voltage0`` hold one entry per actuator (of ``stacks``) at their start."""
    n = stacks.shape[0]
    for a in range(n):
        u[a] = _voltage_at(stacks, lag, command, voltage0, a)
    u[n] = omega * omega * cos_t + alpha * sin_t
    u[n + 1] = omega * omega * sin_t - alpha * cos_t


@njit(cache=True, nogil=True)
def _voltage_at(stacks, lag, command, voltage0, a):
    """Stack ``a``'s voltage deviation from its offset (V) at the instant whose lag column is ``lag``, as
    :func:`_inputs` forms it."""
    return command[a] + (voltage0[a] - command[a]) * stacks[a, lag] - stacks[a, ST_OFFSET]


@njit(cache=True, nogil=True)
def _charge_driven(stacks, radii, weights, electric, a, x, direction):
    """(u, gain): the voltage deviation u (V) whose linear force equals stack ``a``'s at deviation ``x`` (V) when its
    force follows its polarisation charge, q = C x + sum_j w_j p_j (the play states ``electric[a, 3:]`` at the
    step's start, each advanced to ``x``): u = q / C; and gain = du/dx, (C + the weights of the plays that
    ``direction`` (the sign of the voltage's rate over the step) moves) / C.

    The voltage over a step is monotone (the held command through the amplifier's first-order lag), so each
    play's state at any instant of the step is its start state clamped to [x - r, x + r]: exact at every stage."""
    capacitance = stacks[a, ST_CAPACITANCE]
    charge = capacitance * x
    slope = capacitance
    for j in range(radii.shape[1]):
        lower = x - radii[a, j]
        upper = x + radii[a, j]
        state = max(lower, min(upper, electric[a, 3 + j]))
        charge += weights[a, j] * state
        touch = 1e-12 * (abs(x) + radii[a, j])  # a play the last step left at its bound, x rounded a little below
        if (direction > 0.0 and state - lower <= touch) or (direction < 0.0 and upper - state <= touch):
            slope += weights[a, j]
    return charge / capacitance, slope / capacitance


@njit(cache=True, nogil=True)
def _inputs_from_charge(stacks, radii, weights, electric, held, voltage0, u_start, u_half, u_end, n_base):
    """Replace the voltage deviations of every charge-driven stack in the stage inputs by :func:`_charge_driven`'s
    u, and their rates (u' and Omega u', where the reduction couples: ``u_start.shape[0] > n_base``) by gain x
    rate."""
    for a in range(stacks.shape[0]):
        if stacks[a, ST_FORCE_FROM_CHARGE] == 0.0:
            continue
        direction = held[a] - voltage0[a]
        for stage in (u_start, u_half, u_end):
            value, gain = _charge_driven(stacks, radii, weights, electric, a, stage[a], direction)
            stage[a] = value
            if stage.shape[0] > n_base:
                stage[n_base + a] *= gain
                stage[2 * n_base + a] *= gain


@njit(cache=True, nogil=True)
def _input_rates(stacks, lag, command, voltage0, omega, alpha, cos_t, sin_t, u, k):
    """u[k:2k] = u' and u[2k:3k] = Omega u' at one instant, for the truncated modes' coupling (u[:k] as
    :func:`_inputs` fills it): the amplifier lag's rate, and g_A', g_B' at a constant slope ``alpha``."""
    n = stacks.shape[0]
    for a in range(n):
        u[k + a] = (command[a] - voltage0[a]) * stacks[a, lag] / stacks[a, ST_TAU]
    u[k + n] = 3.0 * omega * alpha * cos_t - omega * omega * omega * sin_t
    u[k + n + 1] = 3.0 * omega * alpha * sin_t + omega * omega * omega * cos_t
    for j in range(k):
        u[2 * k + j] = omega * u[k + j]


@njit(cache=True, nogil=True)
def _damping_at(damp, gyro, omega, clock, damping_now):
    """Form ``damping_now = damp + omega gyro`` (column-major) unless it already holds that speed's."""
    if clock[3] == omega:
        return
    n = damp.shape[0]
    for j in range(n):
        for i in range(n):
            damping_now[i, j] = damp[i, j] + omega * gyro[i, j]
    clock[3] = omega


@njit(cache=True, nogil=True)
def _acceleration(lam, damping_now, b, eta, eta_dot, u, out):
    """eta'' = -Lambda eta - (D + Omega G) eta' + B u, column by column (each out[i] summed over j, then k)."""
    n = lam.shape[0]
    for i in range(n):
        out[i] = -lam[i] * eta[i]
    for j in range(n):
        rate = eta_dot[j]
        for i in range(n):
            out[i] -= damping_now[i, j] * rate
    for k in range(u.shape[0]):
        value = u[k]
        for i in range(n):
            out[i] += b[i, k] * value


@njit(cache=True, nogil=True)
def _rk4_step(lam, damp, gyro, b, omega0, omega_m, omega1, h, clock, damping_now, eta, eta_dot, u_start, u_half, u_end,
              stages):
    """One classical Runge-Kutta step of eta'' = -Lambda eta - (D + Omega G) eta' + B u, eta and eta' in place.

    The speeds and inputs at s = 0, h/2 (stages 2 and 3) and h; ``stages`` (6, modes) scratch."""
    n = lam.shape[0]
    k1, k2, k3, k4, e_tmp, v_tmp = stages[0], stages[1], stages[2], stages[3], stages[4], stages[5]
    _damping_at(damp, gyro, omega0, clock, damping_now)
    _acceleration(lam, damping_now, b, eta, eta_dot, u_start, k1)
    for i in range(n):
        e_tmp[i] = eta[i] + 0.5 * h * eta_dot[i]
        v_tmp[i] = eta_dot[i] + 0.5 * h * k1[i]
    _damping_at(damp, gyro, omega_m, clock, damping_now)
    _acceleration(lam, damping_now, b, e_tmp, v_tmp, u_half, k2)
    for i in range(n):
        e_tmp[i] = eta[i] + 0.5 * h * eta_dot[i] + 0.25 * h * h * k1[i]
        v_tmp[i] = eta_dot[i] + 0.5 * h * k2[i]
    _acceleration(lam, damping_now, b, e_tmp, v_tmp, u_half, k3)
    for i in range(n):
        e_tmp[i] = eta[i] + h * eta_dot[i] + 0.5 * h * h * k2[i]
        v_tmp[i] = eta_dot[i] + h * k3[i]
    _damping_at(damp, gyro, omega1, clock, damping_now)
    _acceleration(lam, damping_now, b, e_tmp, v_tmp, u_end, k4)
    # RK4 for the second-order system (Runge-Kutta-Nystrom form of the classical scheme)
    for i in range(n):
        eta[i] = eta[i] + h * eta_dot[i] + h * h / 6.0 * (k1[i] + k2[i] + k3[i])
        eta_dot[i] = eta_dot[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True, nogil=True)
def fused_rk4(lam, damp, gyro, b, omega, h):
    """The RK4 step at a constant speed as one matrix: (2 modes + 3 k, 2 modes) for k inputs, row j the
    column j of F in

        [eta; eta'](t + h) = F [eta; eta'; u(t); u(t + h/2); u(t + h)].

    RK4 is linear in the state and the stage inputs, so F is the step itself applied to the unit
    vectors (:func:`_rk4_step`, nothing derived by hand). Stored transposed (C order), so that
    the step reads each column of F contiguously."""
    n = lam.shape[0]
    k = b.shape[1]
    columns = 2 * n + 3 * k
    out = np.zeros((columns, 2 * n))
    eta, eta_dot = np.zeros(n), np.zeros(n)
    inputs = np.zeros((3, k))
    stages = np.zeros((6, n))
    clock = np.array([0.0, 0.0, 0.0, np.nan, np.nan, 1.0, 0.0])
    damping_now = np.zeros((n, n)).T  # column-major, as the state's
    for column in range(columns):
        eta[:] = 0.0
        eta_dot[:] = 0.0
        inputs[:] = 0.0
        if column < n:
            eta[column] = 1.0
        elif column < 2 * n:
            eta_dot[column - n] = 1.0
        else:
            inputs[(column - 2 * n) // k, (column - 2 * n) % k] = 1.0
        _rk4_step(lam, damp, gyro, b, omega, omega, omega, h, clock, damping_now, eta, eta_dot, inputs[0], inputs[1],
                  inputs[2], stages)
        out[column, :n] = eta
        out[column, n:] = eta_dot
    return out


@njit(cache=True, nogil=True)
def _fused_entry(fused_speeds, omega):
    """Index of ``omega`` (rad/s) among the speeds with a fused step, -1 if it has none."""
    for entry in range(fused_speeds.shape[0]):
        if fused_speeds[entry] == omega:
            return entry
    return -1


@njit(cache=True, nogil=True)
def _fused_step(fused, entry, modal, stage_inputs, stages):
    """[eta; eta'] <- F [eta; eta'; u_start; u_half; u_end] with F = fused[entry] (transposed), column by column.

    ``stage_inputs`` (3, k; 3 k columns where the reduction couples): the rows u_start, u_half, u_end (C-ordered, so one vector of the last
    3 k columns' factors). Over the state as one contiguous vector of 2 modes (``modal`` (2, modes)
    is C-ordered), into the first 2 modes entries of the ``stages`` scratch, then back."""
    size = 2 * modal.shape[1]
    state = modal.reshape(size)
    new = stages.reshape(stages.shape[0] * stages.shape[1])
    for i in range(size):
        new[i] = 0.0
    _add_columns(fused, entry, 0, state, new, size)
    _add_columns(fused, entry, size, stage_inputs.reshape(stage_inputs.shape[0] * stage_inputs.shape[1]), new, size)
    for i in range(size):
        state[i] = new[i]


@njit(cache=True, nogil=True, inline="always")
def _add_columns(fused, entry, first, values, out, size):
    """out[:size] += sum over j of fused[entry, first + j, :size] * values[j], added in the order of j.

    Four columns per pass over ``out``: each entry still gets its terms one at a time in column
    order (the same roundings as one column per pass), but ``out`` is loaded and stored a quarter
    as often, which is what bounds the one-column loop."""
    count = values.shape[0]
    j = 0
    while j + 4 <= count:
        c = first + j
        v0, v1, v2, v3 = values[j], values[j + 1], values[j + 2], values[j + 3]
        for i in range(size):
            out[i] = (((out[i] + fused[entry, c, i] * v0) + fused[entry, c + 1, i] * v1)
                      + fused[entry, c + 2, i] * v2) + fused[entry, c + 3, i] * v3
        j += 4
    while j < count:
        value = values[j]
        for i in range(size):
            out[i] += fused[entry, first + j, i] * value
        j += 1


@njit(cache=True, nogil=True)
def plant_step(p, s, command, frame):
    """Advance the plant one sample period with ``command`` (actuators,) V held, then write the frame at the new time.

    ``p``: :class:`PlantKernel`; ``s``: :class:`PlantKernelState` (updated);
    ``frame`` (p.frame.width,) written in the layout ``p.frame``. A
    non-finite command is treated as the offset voltage (the amplifier
    cannot output NaN); the loop's safety layer is what reports it.
    """
    plant_step_arrays(p.modal_stiffness, p.modal_damping, p.modal_gyroscopic, p.modal_input, p.modal_output,
                      p.residual, p.residual_rate, p.profile, p.play_radii_v, p.play_weights_f, p.noise_std,
                      p.stacks, p.period_s, p.current_offset_a, p.current_drift_a, p.current_drift_rad_s,
                      p.fused_speeds, p.fused, p.frame, s.modal, s.electric, s.clock, s.rng, s.stages, s.inputs,
                      s.damping_now, command, frame)


@njit(cache=True, nogil=True)
def plant_step_arrays(lam, damp, gyro, b, c, residual, residual_rate, profile, radii, weights, noise_std, stacks,
                      period_s, current_offset_a, current_drift_a, current_drift_rad_s, fused_speeds, fused, layout,
                      modal, electric, clock, rng, stages, inputs, damping_now, command, frame):
    """:func:`plant_step` on the fields of a PlantKernel and a PlantKernelState, in their order.

    For a loop that steps the plant every tick: it takes the fields out of the tuples once per run
    (each array taken out of a tuple inside a compiled function costs a reference count, per call).
    """
    actuators = layout.actuators
    n = lam.shape[0]
    n_in = b.shape[1]
    n_base = residual.shape[1]  # the inputs u; n_in = 3 n_base with the truncated modes' coupling
    h = period_s
    t0 = clock[0]
    theta0 = clock[1]
    # held, voltage0: one entry per actuator; u at the step's start, middle and end; u' at its end
    held, voltage0, u_start, u_half, u, u_dot = inputs[0], inputs[1], inputs[2], inputs[3], inputs[4], inputs[5]
    for a in range(actuators):
        held[a] = command[a] if np.isfinite(command[a]) else stacks[a, ST_OFFSET]
        voltage0[a] = electric[a, 0]
    omega0, alpha = _speed(profile, t0)

    # the inputs at s = 0, h/2 and h (the command held through the amplifier's lag, the unbalance forces)
    if clock[4] == theta0:  # the angle the last step ended on (not wrapped since): its cosine and sine
        cos0, sin0 = clock[5], clock[6]
    else:
        cos0, sin0 = np.cos(theta0), np.sin(theta0)
    _inputs(stacks, ST_LAG_START, held, voltage0, omega0, alpha, cos0, sin0, u_start)
    omega_m = omega0 + 0.5 * h * alpha
    theta_m = theta0 + 0.5 * h * omega0 + 0.125 * h * h * alpha
    _inputs(stacks, ST_LAG_HALF, held, voltage0, omega_m, alpha, np.cos(theta_m), np.sin(theta_m), u_half)
    omega1 = omega0 + h * alpha
    theta1 = theta0 + h * omega0 + 0.5 * h * h * alpha
    cos1 = np.cos(theta1)
    sin1 = np.sin(theta1)
    _inputs(stacks, ST_LAG_FULL, held, voltage0, omega1, alpha, cos1, sin1, u)
    if n_in > n_base:  # the truncated modes' coupling: the stage inputs carry u' and Omega u' too
        _input_rates(stacks, ST_LAG_START, held, voltage0, omega0, alpha, cos0, sin0, u_start, n_base)
        _input_rates(stacks, ST_LAG_HALF, held, voltage0, omega_m, alpha, np.cos(theta_m), np.sin(theta_m), u_half,
                     n_base)
        _input_rates(stacks, ST_LAG_FULL, held, voltage0, omega1, alpha, cos1, sin1, u, n_base)
    _inputs_from_charge(stacks, radii, weights, electric, held, voltage0, u_start, u_half, u, n_base)

    entry = _fused_entry(fused_speeds, omega0) if alpha == 0.0 else -1
    if entry >= 0:
        _fused_step(fused, entry, modal, inputs[2:5], stages)
    else:
        _rk4_step(lam, damp, gyro, b, omega0, omega_m, omega1, h, clock, damping_now, modal[0], modal[1], u_start,
                  u_half, u, stages)

    # clock and encoder
    t1 = t0 + h
    clock[0] = t1
    zero_mark = 0.0
    two_pi = 2.0 * np.pi
    if theta1 >= two_pi:
        theta1 -= two_pi * np.floor(theta1 / two_pi)
        zero_mark = 1.0
    clock[1] = theta1
    clock[4] = theta1 if zero_mark == 0.0 else np.nan
    clock[5] = cos1
    clock[6] = sin1

    # input rates at t1, for the damped static correction
    for a in range(actuators):
        u_dot[a] = (held[a] - voltage0[a]) * stacks[a, ST_LAG_FULL] / stacks[a, ST_TAU]
        if stacks[a, ST_FORCE_FROM_CHARGE] != 0.0:  # u is the charge's voltage: its rate the voltage's x its gain
            u_dot[a] *= _charge_driven(stacks, radii, weights, electric, a, _voltage_at(stacks, ST_LAG_FULL, held,
                                                                                        voltage0, a),
                                       held[a] - voltage0[a])[1]
    u_dot[actuators] = 3.0 * omega1 * alpha * cos1 - omega1**3 * sin1
    u_dot[actuators + 1] = 3.0 * omega1 * alpha * sin1 + omega1**3 * cos1

    eta = modal[0]
    # mechanical outputs at t1 (u holds the inputs at s = h): spec sensors, then the stack elongations;
    # column by column, each output summed over the modes, then over the inputs (as a row dot product)
    outputs = c.shape[0]
    base = layout.sensors
    for r in range(outputs):
        frame[base + r] = 0.0
    for i in range(n):
        value = eta[i]
        for r in range(outputs):
            frame[base + r] += c[r, i] * value
    if c.shape[1] > n:  # the truncated modes' coupling: the outputs read eta' and Omega eta' too
        eta_dot = modal[1]
        for i in range(n):
            value = eta_dot[i]
            spun = omega1 * value
            for r in range(outputs):
                frame[base + r] += c[r, n + i] * value + c[r, 2 * n + i] * spun
    for k in range(n_base):
        value = u[k]
        rate = u_dot[k]
        for r in range(outputs):
            frame[base + r] += residual[r, k] * value - residual_rate[r, k] * rate

    # electrics at t1
    period = h
    drift = current_drift_a * np.sin(current_drift_rad_s * t1 + clock[2])
    for a in range(actuators):
        offset = stacks[a, ST_OFFSET]
        voltage = _voltage_at(stacks, ST_LAG_FULL, held, voltage0, a) + offset  # u[a]'s, unless charge-driven
        previous = electric[a, 0]
        electric[a, 0] = voltage
        electric[a, 1] += period * stacks[a, ST_LEAK] * (0.5 * (voltage + previous) - offset)
        x = voltage - offset
        charge = stacks[a, ST_CAPACITANCE] * x + electric[a, 1]
        for j in range(radii.shape[1]):
            state = electric[a, 3 + j]
            state = max(x - radii[a, j], min(x + radii[a, j], state))
            electric[a, 3 + j] = state
            charge += weights[a, j] * state
        charge += stacks[a, ST_CHARGE_GAIN] * frame[layout.true + a]
        frame[layout.current + a] = (charge - electric[a, 2]) / period + current_offset_a + drift
        electric[a, 2] = charge
        frame[layout.voltage + a] = voltage

    frame[layout.time] = t1
    frame[layout.speed] = omega1 / RPM_TO_RAD_S
    frame[layout.angle] = theta1
    frame[layout.zero_mark] = zero_mark
    for ch in range(0, frame.shape[0] - 1, 2):
        if noise_std[ch] != 0.0 or noise_std[ch + 1] != 0.0:
            g0, g1 = gaussian_pair(rng)
            frame[ch] += noise_std[ch] * g0
            frame[ch + 1] += noise_std[ch + 1] * g1
    last = frame.shape[0] - 1
    if frame.shape[0] % 2 == 1 and noise_std[last] != 0.0:
        g0, _ = gaussian_pair(rng)
        frame[last] += noise_std[last] * g0


@njit(cache=True, nogil=True)
def plant_run(p, s, commands, frames):
    """``plant_step`` for every row of commands (n, actuators) into frames (n, channels)."""
    p, s, commands, frames = borrowed((p, s, commands, frames))  # the caller's, for the whole run (dsp.borrow)
    lam, damp, gyro, b, c, residual, residual_rate, profile, radii, weights, noise_std, stacks, period_s, \
        current_offset_a, current_drift_a, current_drift_rad_s, fused_speeds, fused, layout = p
    modal, electric, clock, rng, stages, inputs, damping_now = s
    for k in range(commands.shape[0]):
        plant_step_arrays(lam, damp, gyro, b, c, residual, residual_rate, profile, radii, weights, noise_std, stacks,
                          period_s, current_offset_a, current_drift_a, current_drift_rad_s, fused_speeds, fused,
                          layout, modal, electric, clock, rng, stages, inputs, damping_now, commands[k], frames[k])


def stack_charge_c(electrics, voltage_deviation_v, rate_hz=10_000.0):
    """Electrical charge (C) of one stack for a voltage deviation from its offset (V), sample by sample.

    The plant's own model (linear + play operators + leakage) in numpy, for
    tests and for stating self-sensing parameters; (n,) -> (n,).
    """
    x = np.asarray(voltage_deviation_v, dtype=float)
    plays = np.zeros(len(electrics.play_radii_v))
    leak = 0.0
    previous = x[0] if x.size else 0.0
    out = np.empty_like(x)
    for k, value in enumerate(x):
        leak += electrics.leak_conductance_s * 0.5 * (value + previous) / rate_hz
        previous = value
        for j, radius in enumerate(electrics.play_radii_v):
            plays[j] = max(value - radius, min(value + radius, plays[j]))
        out[k] = electrics.capacitance_f * value + float(np.dot(electrics.play_weights_f, plays)) + leak
    return out
