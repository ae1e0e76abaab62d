"""The rig configuration (TOML): validated up front, one line naming the field and the rule on error.

Every section and field has a default, so ``rt-loop --driver sim`` needs no
file: the IMS test-bench preset with the simulated plant. See docs/loop.md for
the schema; :func:`load_config` reads a file, :func:`parse_config` a dict.
"""

import dataclasses
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from dsp.excitation import excitation_end_s
from dsp.safety import SafetyParams
from hil.spec import PPF_INPUTS
from hil.stack_stroke import STACK_FORCES

CONTROLLERS = ("off", "ppf", "fxlms", "ppf+fxlms")


class ConfigError(ValueError):
    """A rig configuration that breaks a rule; the message names the field."""


def _rule(condition, message):
    if not condition:
        raise ConfigError(message)


@dataclass(frozen=True)
class LoopSection:
    rate_hz: float = 10_000.0
    pace: str = "realtime"  # realtime | fast
    duration_s: float = 10.0
    spin_us: float = 60.0
    status_hz: float = 4.0
    ring_seconds: float = 4.0

    def check(self, where):
        _rule(self.rate_hz > 0, f"{where}.rate_hz must be > 0, got {self.rate_hz:g}")
        _rule(self.pace in ("realtime", "fast"), f"{where}.pace must be realtime or fast, got {self.pace!r}")
        _rule(self.duration_s > 0, f"{where}.duration_s must be > 0, got {self.duration_s:g}")
        _rule(0 <= self.spin_us < 1e6 / self.rate_hz, f"{where}.spin_us must lie in [0, period), got {self.spin_us:g}")
        _rule(2 <= self.status_hz <= 5, f"{where}.status_hz must lie in [2, 5], got {self.status_hz:g}")
        _rule(0.01 <= self.ring_seconds <= 600, f"{where}.ring_seconds must lie in [0.01, 600], got {self.ring_seconds:g}")


DEFAULT_SPEC = "ims_testbench"


@dataclass(frozen=True)
class ModelSection:
    """The rig description the loop believes: the rotor spec (a preset name or a TOML path, nominal or
    updated by rt-identify update) that self-sensing, the controllers' secondary path and the diagnosis are
    designed from, and whose actuators and sensors give every layout. "" = the sim's plant spec
    ([sim].spec), or the IMS preset when neither is set. A rig config needs only this."""

    spec: str = ""

    def check(self, where):
        _rule(isinstance(self.spec, str) and self.spec == self.spec.strip(),
              f"{where}.spec must be a preset name or a TOML path without surrounding spaces, got {self.spec!r}")


def _plane_keyed(item):
    """A [sim].unbalances entry with its plane under ``plane`` (earlier configs' ``ring`` read as it); an entry
    that states both, or is no table, is left for :meth:`SimSection.check` to name."""
    if isinstance(item, dict) and "ring" in item and "plane" not in item:
        ring = item["ring"]  # ring = 2 reads as rt-loop's ring=2 does: plane ring2
        ring = f"ring{ring}" if isinstance(ring, int) and not isinstance(ring, bool) else ring
        return {("plane" if key == "ring" else key): (ring if key == "ring" else value) for key, value in item.items()}
    return item


@dataclass(frozen=True)
class SimSection:
    spec: str = ""  # the simulated plant's spec (preset name or TOML path); "" = the model's ([model].spec)
    seed: int = 0
    speed_rpm: float = 8000.0
    ramp_rpm: tuple = ()  # (start, end, seconds) overrides speed_rpm
    steps_rpm: tuple = ()  # stationary speeds visited in turn (overrides speed_rpm and ramp_rpm)
    dwell_s: float = 3.0  # time at each of steps_rpm
    transition_s: float = 1.0  # linear change between two steps
    # test unbalances {plane = NAME, gmm = G, deg = P}; None: the plant spec's [[test_unbalances]] (the build
    # states them in the run's config); "ring" is read as "plane" (the key of earlier configs)
    unbalances: tuple | None = None
    residual_gmm: float = 10.0
    residual_seed: int = 0  # the rotor's own residual unbalance: the same rotor whatever the noise seed
    noise: bool = True
    sensor_noise_scale: float = 1.0  # the [[sensors]]' noise (stated or their kind's) times this; not the stacks'
    perturb_stiffness: float = 0.0
    perturb_damping: float = 0.0
    perturb_mass: float = 0.0
    max_mode_hz: float = 0.0  # the plant's modes kept; 0: min(2500 Hz, 0.4 x rate_hz) (hil.plant.default_max_mode_hz)
    truncated_modes: str = "auto"  # auto | static | coupled: the plant's reduction (hil.reduced)
    stack_force: str = "voltage"  # voltage | charge: what drives the plant's stack force (STACK_FORCES)

    def __post_init__(self):
        if isinstance(self.unbalances, (list, tuple)):
            object.__setattr__(self, "unbalances", tuple(_plane_keyed(item) for item in self.unbalances))

    def check(self, where):
        _rule(self.speed_rpm >= 0, f"{where}.speed_rpm must be >= 0, got {self.speed_rpm:g}")
        if self.ramp_rpm:
            _rule(len(self.ramp_rpm) == 3 and self.ramp_rpm[2] > 0 and min(self.ramp_rpm[:2]) >= 0,
                  f"{where}.ramp_rpm must be [start_rpm, end_rpm, seconds > 0], got {list(self.ramp_rpm)!r}")
        _rule(all(isinstance(v, (int, float)) and v >= 0 for v in self.steps_rpm),
              f"{where}.steps_rpm must be speeds >= 0, got {list(self.steps_rpm)!r}")
        _rule(self.dwell_s > 0 and self.transition_s > 0, f"{where}.dwell_s and transition_s must be > 0")
        _rule(self.unbalances is None or isinstance(self.unbalances, tuple),
              f"{where}.unbalances must be an array of {{plane = NAME, gmm = G, deg = P}}, got {self.unbalances!r}")
        for index, item in enumerate(self.unbalances or ()):
            _rule(isinstance(item, dict) and set(item) <= {"plane", "gmm", "deg"} and "plane" in item and "gmm" in item
                  and isinstance(item["plane"], str),
                  f"{where}.unbalances[{index}] must be {{plane = NAME, gmm = G, deg = P}} (deg optional), got {item!r}")
            for key in ("gmm", "deg"):
                value = item.get(key, 0.0)
                _rule(isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value),
                      f"{where}.unbalances[{index}].{key} must be a finite number, got {value!r}")
            _rule(item["gmm"] >= 0, f"{where}.unbalances[{index}].gmm must be >= 0, got {item['gmm']!r}")
        _rule(self.residual_gmm >= 0, f"{where}.residual_gmm must be >= 0")
        _rule(isinstance(self.sensor_noise_scale, (int, float)) and not isinstance(self.sensor_noise_scale, bool)
              and math.isfinite(self.sensor_noise_scale) and self.sensor_noise_scale >= 0,
              f"{where}.sensor_noise_scale must be a finite number >= 0, got {self.sensor_noise_scale!r}")
        _rule(isinstance(self.max_mode_hz, (int, float)) and not isinstance(self.max_mode_hz, bool)
              and math.isfinite(self.max_mode_hz) and self.max_mode_hz >= 0,
              f"{where}.max_mode_hz must be >= 0 Hz (0: from the loop rate), got {self.max_mode_hz!r}")
        _rule(self.truncated_modes in ("auto", "static", "coupled"),
              f"{where}.truncated_modes must be auto, static or coupled, got {self.truncated_modes!r}")
        _rule(self.stack_force in STACK_FORCES,
              f"{where}.stack_force must be voltage (the force linear in the stack's voltage) or charge (linear in its "
              f"polarisation charge, with its hysteresis), got {self.stack_force!r}")


FIT_AMPLITUDES_V = (10.0, 30.0, 60.0, 120.0, 200.0)  # the default fit amplitudes (V), the loop's since the start
# A table for closed loop: FxLMS holds the stacks' 1X at 1-6 V on the IMS rig, below the default's first row, where
# the default reads the 10 V loop's slope (-4.3 nm/V on the IMS stack); rows down to 0.5 V, closer below 30 V where
# the slope changes fastest, leave the leak's rate mismatch (0.7 nm/V at 10000 rpm; docs/diagnosis.md).
CLOSED_LOOP_FIT_AMPLITUDES_V = (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 30.0, 60.0, 120.0, 200.0)


@dataclass(frozen=True)
class SelfSenseSection:
    """Filter of the chain, and its parameters: stated from the model unless given here.

    ``amplitude_v``/``capacitance_f``/``loss_angle_rad``: an identified ellipse
    table (one row per amplitude), used for every actuator; empty = each
    stack's nominal model (the model spec's ``electrics``) fitted at its ``fit_frequency_hz``
    to sines of each of ``fit_amplitudes_v`` (V, 0-peak, strictly increasing; the table holds its
    first row below the smallest, so a chain whose stacks run below it, as FxLMS drives them to a
    few volts, reads the loop's slope there: :data:`CLOSED_LOOP_FIT_AMPLITUDES_V` fits down to 0.5 V).
    ``gain_m_per_c``: f1^-1; 0 = 1 / (n d33 k_act) of each actuator's bearing.
    """

    order: int = 0  # 0: from the loop rate, 200 down to 4 kHz, 25 ms of group delay below (:func:`selfsense_order`)
    pass_lo_hz: float = 40.0
    pass_hi_hz: float = 0.0  # 0: from the loop rate, min(1000 Hz, 0.4 rate_hz) (:func:`selfsense_pass_hi_hz`)
    model: str = "ellipse"  # ellipse | linear
    amplitude_v: tuple = ()
    capacitance_f: tuple = ()
    loss_angle_rad: tuple = ()
    gain_m_per_c: float = 0.0
    fit_amplitudes_v: tuple = FIT_AMPLITUDES_V

    def check(self, where):
        _rule(isinstance(self.order, int) and not isinstance(self.order, bool) and self.order >= 0,
              f"{where}.order must be an integer >= 0 (0: from the loop rate), got {self.order!r}")
        _rule(math.isfinite(self.pass_hi_hz) and self.pass_hi_hz >= 0,
              f"{where}.pass_hi_hz must be >= 0 (0: from the loop rate), got {self.pass_hi_hz!r}")
        _rule(self.model in ("ellipse", "linear"), f"{where}.model must be ellipse or linear, got {self.model!r}")
        _rule(len(self.amplitude_v) == len(self.capacitance_f) == len(self.loss_angle_rad),
              f"{where}: amplitude_v, capacitance_f and loss_angle_rad must have the same length")
        _rule(math.isfinite(self.gain_m_per_c) and self.gain_m_per_c >= 0,
              f"{where}.gain_m_per_c must be >= 0 (0: from the model), got {self.gain_m_per_c!r}")
        amplitudes = self.fit_amplitudes_v
        _rule(len(amplitudes) >= 1 and all(isinstance(a, (int, float)) and not isinstance(a, bool)
                                           and math.isfinite(a) and a > 0 for a in amplitudes),
              f"{where}.fit_amplitudes_v must be one or more finite voltages > 0, got {list(amplitudes)!r}")
        _rule(all(b > a for a, b in zip(amplitudes, amplitudes[1:])),
              f"{where}.fit_amplitudes_v must be strictly increasing (one fit per amplitude), got {list(amplitudes)!r}")
        _rule(not self.amplitude_v or tuple(amplitudes) == FIT_AMPLITUDES_V,
              f"{where}: fit_amplitudes_v fits the stacks' nominal model, and amplitude_v states an identified table "
              "instead; give one of them")


PASS_HI_DEFAULT_HZ = 1000.0  # the thesis's upper band edge
PASS_HI_RATE_FRACTION = 0.4  # below the FIR's upper stop edge 1.1 x pass_hi_hz < rate / 2


ORDER_DEFAULT = 200  # the thesis's FIR order at 10 kHz


LOWEST_DERIVED_RATE_HZ = 800.0  # below it a 25 ms filter has fewer than 40 taps: the self-sensed 1X goes wrong


def selfsense_order(config):
    """The self-sensing FIR's order: [selfsense].order, or (0) 200 where the rate is 4 kHz or more, else
    the even order of 25 ms group delay (at the serial link's 2 kHz 100: 200 would delay by 50 ms).
    ConfigError below 800 Hz without an order of the config's own: the derived filter would be too short
    (order 14 at 272 Hz put the self-sensed 1X 68 % off)."""
    given = config.selfsense.order
    if given > 0:
        return given
    rate = config.loop.rate_hz
    if rate < LOWEST_DERIVED_RATE_HZ:
        raise ConfigError(f"[loop].rate_hz {rate:g} Hz: the self-sensing filter is derived from the rate from "
                          f"{LOWEST_DERIVED_RATE_HZ:g} Hz up (order 40 there); below, set [selfsense].order and "
                          "pass_hi_hz yourself")
    return min(ORDER_DEFAULT, 2 * round(0.025 * rate))


def selfsense_pass_hi_hz(config):
    """The self-sensing band's upper edge (Hz): [selfsense].pass_hi_hz, or (0) 1000 Hz where the loop rate
    allows it, 0.4 x the rate below 2500 Hz (at the serial link's 2 kHz: 800 Hz)."""
    given = config.selfsense.pass_hi_hz
    return given if given > 0 else min(PASS_HI_DEFAULT_HZ, PASS_HI_RATE_FRACTION * config.loop.rate_hz)


@dataclass(frozen=True)
class DiagnosisSection:
    """The diagnosis thread: live 1X display, and unbalance diagnosis against a reference recording.

    ``reference``: an rt-loop recording of the same speeds without the test
    unbalance ("" = no estimation, operating points only). ``closed_loop``:
    auto = eq. 5.36 whenever a controller acts.
    """

    revolutions: int = 8  # the live 1X display
    period_s: float = 0.25
    reference: str = ""
    method: str = "wls"  # ls | wls
    candidates: str = "planes"  # planes | nodes ("rings", earlier versions' name for planes, reads as it)
    sensors: str = "virtual"  # diag.sensor_set: virtual, true, spec sensor kinds or names, comma-separated
    closed_loop: str = "auto"  # auto | on | off
    voltages: str = "measured"  # the voltage phasors of eq. 5.36: measured (sampled with the displacements) | command
    stack_force: str = ""  # what drives the stacks' force, for eq. 5.36 (STACK_FORCES); "": [sim] stack_force's
    two_unbalances: bool = False
    window_revolutions: int = 16
    max_spread_rpm: float = 10.0
    bin_rpm: float = 100.0
    min_windows: int = 3
    threshold: float = 1.0  # eq. 6.1 relative deviation that makes an event

    def __post_init__(self):
        if self.candidates == "rings":  # earlier configs' (and recordings') name for the spec's planes
            object.__setattr__(self, "candidates", "planes")

    def check(self, where):
        _rule(self.revolutions >= 1, f"{where}.revolutions must be >= 1, got {self.revolutions}")
        _rule(0.01 <= self.period_s <= 10, f"{where}.period_s must lie in [0.01, 10], got {self.period_s:g}")
        _rule(self.method in ("ls", "wls"), f"{where}.method must be ls or wls, got {self.method!r}")
        _rule(self.candidates in ("planes", "nodes"), f"{where}.candidates must be planes or nodes, got {self.candidates!r}")
        items = self.sensors.split(",") if isinstance(self.sensors, str) else [""]
        _rule(all(re.fullmatch(r"[A-Za-z0-9_]+", x.strip()) for x in items),
              f"{where}.sensors must be a comma-separated list of virtual, true, sensor kinds or sensor names, got "
              f"{self.sensors!r}")
        _rule(self.voltages in ("command", "measured"),
              f"{where}.voltages must be command or measured, got {self.voltages!r}")
        _rule(self.closed_loop in ("auto", "on", "off"),
              f"{where}.closed_loop must be auto, on or off, got {self.closed_loop!r}")
        _rule(self.stack_force in ("",) + STACK_FORCES,
              f"{where}.stack_force must be voltage, charge or \"\" (the [sim] stack_force), got {self.stack_force!r}")
        _rule(self.window_revolutions >= 1, f"{where}.window_revolutions must be >= 1, got {self.window_revolutions}")
        _rule(self.max_spread_rpm > 0, f"{where}.max_spread_rpm must be > 0, got {self.max_spread_rpm:g}")
        _rule(self.bin_rpm > 0, f"{where}.bin_rpm must be > 0, got {self.bin_rpm:g}")
        _rule(self.min_windows >= 1, f"{where}.min_windows must be >= 1, got {self.min_windows}")
        _rule(self.threshold > 0, f"{where}.threshold must be > 0, got {self.threshold:g}")

    def closed_loop_with(self, controller_mode):
        """Whether eq. 5.36 applies for this controller mode."""
        return self.closed_loop == "on" or (self.closed_loop == "auto" and controller_mode != "off")


@dataclass(frozen=True)
class ControllerSection:
    """Controllers by actuator name (names of the model spec's actuators, checked when the loop is built).

    ``ppf_actuators`` empty = every actuator; ``fxlms_actuators`` and ``fxlms_sensors`` empty = the
    actuators at the first plane of the first active bearing (the IMS rig: 2H, 2V). ``ppf_freq_hz``,
    ``ppf_damping``, ``ppf_gain`` 0 and ``ppf_input`` "" = the model spec's ``[ppf]`` (hil.rig.ppf_tuning).
    """

    mode: str = "off"
    ppf_actuators: tuple = ()
    ppf_freq_hz: float = 0.0  # 0: the spec's [ppf].freq_hz
    ppf_damping: float = 0.0  # 0: the spec's [ppf].damping
    ppf_gain: float = 0.0  # eq. A.1 g in V rad^2/s^2 per m of the input; 0: the spec's [ppf].gain_v_rad2_per_s2_m
    ppf_input: str = ""  # elongation | compression | gauge_elongation | gauge_compression | sensor; "": the spec's [ppf].input (elongation where it states none)
    fxlms_actuators: tuple = ()
    fxlms_sensors: tuple = ()
    fxlms_mu: float = 0.0  # normalised step; 0: from the loop rate (fxlms_mu below), 0.03 at 10 kHz
    fxlms_gamma: float = 1e-6
    fxlms_on_s: float = 0.0
    fxlms_grid_hz: tuple = (40.0, 320.0, 2.0)
    secondary_path: str = ""  # an identified table (rt-identify secondary-path); "": from the FE model

    def check(self, where):
        _rule(self.mode in CONTROLLERS, f"{where}.mode must be one of {', '.join(CONTROLLERS)}, got {self.mode!r}")
        for name in ("ppf_actuators", "fxlms_actuators", "fxlms_sensors"):
            values = getattr(self, name)
            _rule(all(isinstance(v, str) and v for v in values) and len(set(values)) == len(values),
                  f"{where}.{name} must be distinct actuator names, got {list(values)!r}")
        for name in ("ppf_freq_hz", "ppf_damping"):
            value = getattr(self, name)
            _rule(isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                  and value >= 0, f"{where}.{name} must be >= 0 (0: the model spec's [ppf]), got {value!r}")
        _rule(self.ppf_damping < 10, f"{where}.ppf_damping must be < 10, got {self.ppf_damping:g}")
        _rule(isinstance(self.ppf_gain, (int, float)) and not isinstance(self.ppf_gain, bool)
              and math.isfinite(self.ppf_gain),
              f"{where}.ppf_gain must be a finite number (0: the model spec's [ppf]), got {self.ppf_gain!r}")
        _rule(self.ppf_input in ("",) + PPF_INPUTS,
              f"{where}.ppf_input must be {', '.join(PPF_INPUTS[:-1])} or {PPF_INPUTS[-1]} (\"\": the model spec's [ppf]), "
              f"got {self.ppf_input!r}")
        _rule(self.fxlms_on_s >= 0, f"{where}.fxlms_on_s must be >= 0")
        _rule(math.isfinite(self.fxlms_mu) and self.fxlms_mu >= 0,
              f"{where}.fxlms_mu must be a finite step >= 0 (0: from the loop rate), got {self.fxlms_mu:g}")
        _rule(len(self.fxlms_grid_hz) == 3 and 0 < self.fxlms_grid_hz[0] < self.fxlms_grid_hz[1]
              and self.fxlms_grid_hz[2] > 0,
              f"{where}.fxlms_grid_hz must be [start_hz, stop_hz, step_hz], got {list(self.fxlms_grid_hz)!r}")


EXCITATIONS = ("none", "chirp", "stepped_sine", "sine")


FXLMS_MU_REFERENCE = 0.03  # the normalised step at 10 kHz (the FxLMS demo: -98.5 % in 7-8 s)
FXLMS_MU_REFERENCE_RATE_HZ = 10_000.0
FXLMS_MU_MAX = 0.5


def fxlms_mu(config):
    """The FxLMS normalised step: [controller].fxlms_mu, or (0) 0.03 x 10 kHz / the loop rate, at most 0.5.

    The weights take one step per sample, so a step that suits 10 kHz would adapt 5x slower in seconds
    at the serial link's 2 kHz; scaled with the rate, a switch-on settles in the same loop time at every
    rate (0.06 at 5 kHz, 0.15 at 2 kHz). The cap keeps a very low rate's step well inside the normalised
    step's stable range."""
    given = config.controller.fxlms_mu
    if given > 0:
        return given
    return min(FXLMS_MU_MAX, FXLMS_MU_REFERENCE * (FXLMS_MU_REFERENCE_RATE_HZ / config.loop.rate_hz))


def speed_range_rpm(sim):
    """(lowest, highest) shaft speed in rpm of the sim's speed program (steps, ramp or constant)."""
    if sim.steps_rpm:
        return float(min(sim.steps_rpm)), float(max(sim.steps_rpm))
    if sim.ramp_rpm:
        return float(min(sim.ramp_rpm[:2])), float(max(sim.ramp_rpm[:2]))
    return float(sim.speed_rpm), float(sim.speed_rpm)


@dataclass(frozen=True)
class ExcitationSection:
    """A test signal added to the commands of ``actuators`` (identification runs; dsp.excitation)."""

    kind: str = "none"  # none | chirp | stepped_sine | sine
    actuators: tuple = ()  # by name; empty = the first actuator of the model spec
    start_s: float = 0.5  # loop time it begins
    amplitude_v: float = 50.0  # chirp and stepped sine: 0-peak, V (100 V to 600 Hz needs 3.8e5 V/s of slew)
    f0_hz: float = 0.1  # chirp: start frequency
    f1_hz: float = 600.0  # chirp: end frequency
    duration_s: float = 20.0  # chirp: length
    freqs_hz: tuple = ()  # stepped sine: the frequencies in turn; sine: its one frequency
    amplitudes_v: tuple = ()  # sine: the amplitudes in turn
    dwell_s: float = 1.0  # stepped sine and sine: time at each step

    def check(self, where):
        _rule(self.kind in EXCITATIONS, f"{where}.kind must be one of {', '.join(EXCITATIONS)}, got {self.kind!r}")
        _rule(all(isinstance(a, str) and a for a in self.actuators) and len(set(self.actuators)) == len(self.actuators),
              f"{where}.actuators must be distinct actuator names, got {list(self.actuators)!r}")
        _rule(self.start_s >= 0 and self.duration_s > 0 and self.dwell_s > 0,
              f"{where}.start_s must be >= 0, duration_s and dwell_s > 0")
        _rule(self.amplitude_v > 0, f"{where}.amplitude_v must be > 0, got {self.amplitude_v:g}")
        _rule(0 < self.f0_hz < self.f1_hz, f"{where}.f0_hz must lie in (0, f1_hz), got {self.f0_hz:g}, {self.f1_hz:g}")
        _rule(all(isinstance(f, (int, float)) and f > 0 for f in self.freqs_hz),
              f"{where}.freqs_hz must be frequencies > 0, got {list(self.freqs_hz)!r}")
        _rule(all(isinstance(v, (int, float)) and v > 0 for v in self.amplitudes_v),
              f"{where}.amplitudes_v must be amplitudes > 0, got {list(self.amplitudes_v)!r}")
        if self.kind == "stepped_sine":
            _rule(len(self.freqs_hz) >= 1, f"{where}.freqs_hz: a stepped sine needs at least one frequency")
        if self.kind == "sine":
            _rule(len(self.freqs_hz) == 1 and len(self.amplitudes_v) >= 1,
                  f"{where}: a sine needs one frequency in freqs_hz and its amplitudes in amplitudes_v")


def _check_safety(self, where):
    try:  # watchdog_ticks 0: derived from the link (link_watchdogs), so any value >= 1 stands in for the check
        SafetyParams(**{**dataclasses.asdict(self), "watchdog_ticks": self.watchdog_ticks or 1})
    except ValueError as error:
        raise ConfigError(f"{where}.{error}") from None


def _safety_section():
    """[safety] has the fields and defaults of dsp.safety.SafetyParams (one source of truth), minus the
    rate, which is the loop's, and with ``watchdog_ticks`` 0 by default: derived from the link
    (:func:`link_watchdogs`)."""
    fields = [(f.name, f.type, field(default=0 if f.name == "watchdog_ticks" else f.default))
              for f in dataclasses.fields(SafetyParams) if f.name != "rate_hz"]
    return dataclasses.make_dataclass("SafetySection", fields, namespace={"check": _check_safety}, frozen=True)


SafetySection = _safety_section()


DRIVERS = ("sim", "can", "serial", "shm", "replay")


# How the DAQ samples, for the diagnosis (diag.recording.compensation, diag.estimation.actuator_influence): "held",
# it holds each command over a sample (zero-order) and samples every channel at the instant the next is applied, the
# end of the hold before it (the sim's plant, the fake DAQ, a DAQ sampling with its DAC's update), so a stack
# voltage sample lags the fundamental that drives the stack and a channel that follows the voltage within a sample
# (a stack's own elongation) carries the hold's images; "ideal", every sample taken as the fundamental of a
# continuous signal (no model between: the diagnosis before 2026-12-21).
DAQ_SAMPLINGS = ("held", "ideal")


@dataclass(frozen=True)
class DriverSection:
    """Which driver feeds the loop, and its link (docs/drivers.md). Fields of other drivers are ignored."""

    name: str = "sim"
    interface: str = "socketcan"  # can: any python-can interface (socketcan, virtual, pcan, kvaser, ...)
    channel: str = "can0"  # can: the interface's channel
    bitrate: int = 1_000_000  # can: arbitration bit rate, bit/s
    data_bitrate: int = 5_000_000  # can: CAN FD data-phase bit rate, bit/s
    dbc: str = ""  # can, serial: DBC file of the frames ("": generated from the model spec, see rt-layout)
    device: str = "/dev/ttyUSB0"  # serial: any pymavlink connection string (device, udpin:..., tcp:...)
    baud: int = 921_600  # serial
    samples_per_block: int = 5  # serial: samples per TUNNEL message (CAN: fixed by the DBC)
    shm_path: str = "/dev/shm/rotorsense"  # shm: the segment the DAQ process writes (docs/drivers.md)
    recording: str = ""  # replay: the HDF5 recording
    replay_pace: str = "original"  # replay: original | fast
    watchdog_ms: float = 0.0  # can, serial, shm, replay: no input for this long -> link fault (0: link_watchdogs)
    give_up_s: float = 2.0  # after a link fault, no input for this long ends the run
    reconnect_s: float = 5.0  # serial: how long to try reopening a lost connection
    command_delay_ticks: int = 0  # samples from a command to the plant, for the secondary path (0: one block)
    sampling: str = "held"  # how the DAQ holds and samples, for the diagnosis (DAQ_SAMPLINGS)

    def check(self, where):
        _rule(self.name in DRIVERS, f"{where}.name must be one of {', '.join(DRIVERS)}, got {self.name!r}")
        _rule(self.bitrate > 0 and self.data_bitrate > 0, f"{where}.bitrate and data_bitrate must be > 0")
        _rule(self.baud > 0, f"{where}.baud must be > 0, got {self.baud}")
        _rule(1 <= self.samples_per_block <= 255, f"{where}.samples_per_block must lie in 1..255, "
              f"got {self.samples_per_block}")
        _rule(self.replay_pace in ("original", "fast"),
              f"{where}.replay_pace must be original or fast, got {self.replay_pace!r}")
        _rule(math.isfinite(self.watchdog_ms) and self.watchdog_ms >= 0 and math.isfinite(self.give_up_s)
              and self.give_up_s > 0 and self.reconnect_s >= 0,
              f"{where}.watchdog_ms must be finite and >= 0 (0: derived from the link), give_up_s finite and > 0, "
              "reconnect_s >= 0")
        _rule(self.command_delay_ticks >= 0, f"{where}.command_delay_ticks must be >= 0")
        _rule(self.sampling in DAQ_SAMPLINGS,
              f"{where}.sampling must be one of {', '.join(DAQ_SAMPLINGS)}, got {self.sampling!r}")
        if self.name == "replay":
            _rule(bool(self.recording), f"{where}.recording: the replay driver needs a recording")


@dataclass(frozen=True)
class RigConfig:
    """A run's configuration: its sections (what a config file holds), and ``specs``, the rotor specs it names
    kept by value (hil.spec_document.SpecDocument, by the name a section gives; empty until
    hil.rig.pin_specs captures them): where one is kept, everything built from this config reads it, never
    the file."""

    loop: LoopSection = field(default_factory=LoopSection)
    driver: DriverSection = field(default_factory=DriverSection)
    model: ModelSection = field(default_factory=ModelSection)
    sim: SimSection = field(default_factory=SimSection)
    selfsense: SelfSenseSection = field(default_factory=SelfSenseSection)
    controller: ControllerSection = field(default_factory=ControllerSection)
    safety: SafetySection = field(default_factory=SafetySection)
    diagnosis: DiagnosisSection = field(default_factory=DiagnosisSection)
    excitation: ExcitationSection = field(default_factory=ExcitationSection)
    specs: tuple = ()

    @property
    def model_spec(self):
        """The spec the loop believes (self-sensing, controllers, diagnosis, layouts): [model], else [sim]."""
        return self.model.spec or self.sim.spec or DEFAULT_SPEC

    @property
    def plant_spec(self):
        """The spec the simulator runs: [sim].spec, else the model's."""
        return self.sim.spec or self.model_spec

    def replace(self, section, **changes):
        """A copy with fields of one section changed (validated)."""
        updated = dataclasses.replace(getattr(self, section), **changes)
        updated.check(f"[{section}]")
        return dataclasses.replace(self, **{section: updated})

    def kept_spec(self, name):
        """The SpecDocument kept for spec ``name`` (as a section names it), or None: read from its file."""
        return next((document for document in self.specs if document.name == name), None)

    def with_specs(self, documents):
        """A copy keeping ``documents`` (SpecDocuments) too, each in place of one kept by the same name."""
        names = {document.name for document in documents}
        return dataclasses.replace(self, specs=tuple(d for d in self.specs if d.name not in names) + tuple(documents))


SECTIONS = tuple(f.name for f in dataclasses.fields(RigConfig) if f.name != "specs")


def config_sections(config):
    """A config's sections as a JSON-ready dict (what :func:`parse_config` reads back; the kept specs not)."""
    return {name: dataclasses.asdict(getattr(config, name)) for name in SECTIONS}


STALE_FLOOR_SAMPLES = 10  # the stale-input watchdog never trips on fewer held samples than this
STALE_LOST_BLOCKS = 2  # ... nor on fewer lost blocks in a row than this (it trips on the next held sample)
LINK_WATCHDOG_FLOOR_MS = 100.0  # the link watchdog never trips on a shorter silence than this
LINK_WATCHDOG_BLOCKS = 20  # ... nor on fewer block periods


def link_watchdogs(config, block_samples):
    """(stale-input samples, link watchdog ms) of a run whose link carries ``block_samples`` samples per block.

    Each is the config's where it sets one (``[safety].watchdog_ticks``, ``[driver].watchdog_ms``), else the
    rule (docs/drivers.md, "Watchdogs"): the stale-input watchdog trips on the first held sample after
    STALE_LOST_BLOCKS whole blocks lost in a row, and never below STALE_FLOOR_SAMPLES
    (``max(10, 2 N + 1)``: 10 for one sample a block, 11 for serial's 5); the link watchdog on a silence of
    LINK_WATCHDOG_BLOCKS block periods, never below LINK_WATCHDOG_FLOOR_MS (``max(100 ms, 20 N / rate)``).
    """
    samples = max(int(block_samples), 1)
    stale = config.safety.watchdog_ticks or max(STALE_FLOOR_SAMPLES, STALE_LOST_BLOCKS * samples + 1)
    link_ms = config.driver.watchdog_ms or max(LINK_WATCHDOG_FLOOR_MS,
                                               LINK_WATCHDOG_BLOCKS * samples / config.loop.rate_hz * 1e3)
    _rule(link_ms < config.driver.give_up_s * 1e3,
          f"[driver].give_up_s ({config.driver.give_up_s:g} s) must exceed the link watchdog ({link_ms:g} ms"
          + (", derived from the link" if not config.driver.watchdog_ms else "") + "): the run ends that long after "
          "a link fault")
    return int(stale), float(link_ms)


def steps_duration_s(sim):
    """Loop time that visits every speed of ``sim.steps_rpm`` for its dwell."""
    return len(sim.steps_rpm) * sim.dwell_s + (len(sim.steps_rpm) - 1) * sim.transition_s


OVERLAY_SECTIONS = {
    "driver": ("name", "interface", "channel", "bitrate", "data_bitrate", "dbc", "device", "baud", "shm_path", "recording",
               "replay_pace", "watchdog_ms"),
    "loop": ("duration_s", "pace", "rate_hz"),
    "sim": ("speed_rpm", "ramp_rpm", "steps_rpm", "dwell_s", "unbalances", "seed", "noise"),
    "controller": ("mode", "fxlms_on_s"),
    "excitation": ("kind", "actuators"),
    "diagnosis": ("reference", "two_unbalances"),
}


def overlay(config, **values):
    """The one place run options go onto a config (rt-loop's flags, a session's arguments).

    ``values``: fields of the sections in :data:`OVERLAY_SECTIONS` by their bare name (``driver`` for
    ``[driver].name``, ``controller`` for ``[controller].mode``, ``excite`` for ``[excitation].kind``), None
    = keep the config's. A speed given replaces the config's speed program: ``speed_rpm`` clears
    ``ramp_rpm`` and ``steps_rpm``, ``ramp_rpm`` clears ``steps_rpm``. Without a ``duration_s``, a steps
    program runs for its dwells and an excitation to its end (plus 0.5 s). ConfigError names a bad value.
    """
    aliases = {"driver": ("driver", "name"), "controller": ("controller", "mode"), "excite": ("excitation", "kind"),
               "excite_actuators": ("excitation", "actuators")}
    changes = {}
    for key, value in values.items():
        if value is None:
            continue
        section, field_name = aliases.get(key, (None, key))
        if section is None:
            section = next((s for s, names in OVERLAY_SECTIONS.items() if key in names), None)
        _rule(section is not None, f"unknown run option {key!r}")
        changes.setdefault(section, {})[field_name] = value
    sim = changes.get("sim", {})
    if "speed_rpm" in sim:
        sim.setdefault("ramp_rpm", ())
        sim.setdefault("steps_rpm", ())
    if sim.get("ramp_rpm"):
        sim.setdefault("steps_rpm", ())
    for section, fields in changes.items():
        config = config.replace(section, **fields)
    if "duration_s" not in changes.get("loop", {}):
        if config.sim.steps_rpm:
            config = config.replace("loop", duration_s=steps_duration_s(config.sim))
        elif config.excitation.kind != "none":
            config = config.replace("loop", duration_s=max(config.loop.duration_s,
                                                           excitation_end_s(config.excitation) + 0.5))
    return config


def _coerce(value, default, where):
    """Check one TOML value against the type of its default."""
    if isinstance(default, bool):
        _rule(isinstance(value, bool), f"{where} must be true or false, got {value!r}")
        return value
    if isinstance(default, int):
        _rule(isinstance(value, int) and not isinstance(value, bool), f"{where} must be an integer, got {value!r}")
        return value
    if isinstance(default, float):
        _rule(isinstance(value, (int, float)) and not isinstance(value, bool), f"{where} must be a number, got {value!r}")
        _rule(math.isfinite(value), f"{where} must be finite, got {value!r}")
        return float(value)
    if isinstance(default, str):
        _rule(isinstance(value, str), f"{where} must be a string, got {value!r}")
        return value
    if isinstance(default, tuple) or (default is None and isinstance(value, list)):
        _rule(isinstance(value, list), f"{where} must be an array, got {value!r}")
        return tuple(value)
    return value


def parse_config(data):
    """A validated :class:`RigConfig` from a TOML-shaped dict."""
    sections = {f.name: f for f in dataclasses.fields(RigConfig) if f.name in SECTIONS}
    unknown = sorted(set(data) - set(sections))
    _rule(not unknown, f"unknown section [{unknown[0]}]" if unknown else "")
    built = {}
    for name, spec in sections.items():
        default = spec.default_factory()
        raw = data.get(name, {})
        _rule(isinstance(raw, dict), f"[{name}] must be a table")
        fields = {f.name: f for f in dataclasses.fields(default)}
        extra = sorted(set(raw) - set(fields))
        _rule(not extra, f"[{name}]: unknown field {extra[0]!r}" if extra else "")
        values = {key: _coerce(value, getattr(default, key), f"[{name}].{key}") for key, value in raw.items()}
        section = dataclasses.replace(default, **values)
        section.check(f"[{name}]")
        built[name] = section
    return RigConfig(**built)


def load_config(path):
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as error:
        raise ConfigError(f"{path}: cannot read: {error.strerror}") from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{path}: not valid TOML: {error}") from None
    try:
        return parse_config(data)
    except ConfigError as error:
        raise ConfigError(f"{path}: {error}") from None


def _toml_value(value, where):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        _rule(math.isfinite(value), f"{where}: cannot write {value!r} to TOML")
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v, where) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(v, where)}" for k, v in value.items()) + "}"
    raise ConfigError(f"{where}: cannot write a {type(value).__name__} to TOML")


def dump_config(data, header=""):
    """TOML text of a config-shaped dict {section: {field: value}} (what :func:`parse_config` reads back)."""
    lines = [f"# {line}" for line in header.splitlines()]
    for section, fields in data.items():
        lines += ["", f"[{section}]"]
        lines += [f"{key} = {_toml_value(value, f'[{section}].{key}')}" for key, value in fields.items()]
    return "\n".join(lines).lstrip("\n") + "\n"


def dump_toml(data, header=""):
    """TOML text of nested dicts and lists of dicts (a rotor spec's shape: [table], [a.b], [[array]])."""
    lines = [f"# {line}" for line in header.splitlines()]

    def scalars(table, where):
        return [f"{k} = {_toml_value(v, f'{where}.{k}')}" for k, v in table.items()
                if not isinstance(v, dict) and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v))]

    def emit(table, prefix):
        for key, value in table.items():
            name = f"{prefix}.{key}" if prefix else key
            if isinstance(value, dict):
                lines.extend(["", f"[{name}]", *scalars(value, name)])
                emit({k: v for k, v in value.items() if isinstance(v, (dict, list))}, name)
            elif isinstance(value, list) and value and all(isinstance(x, dict) for x in value):
                for item in value:  # nested tables and arrays of tables belong to the item just opened
                    lines.extend(["", f"[[{name}]]", *scalars(item, name)])
                    emit({k: v for k, v in item.items() if isinstance(v, (dict, list))}, name)

    top = scalars(data, "")
    lines.extend(top)
    emit(data, "")
    return "\n".join(lines).lstrip("\n") + "\n"
