"""Assemble everything the compiled loop needs from a :class:`hil.config.RigConfig`.

Self-sensing and FxLMS here use *stated* parameters derived from the model
spec (``[model].spec``: its stacks' nominal electrical model fitted by
ellipses, its FE model's secondary path), never the plant's truth (the sim's
``[sim].spec`` with its ``perturb_*``); identifying them from excitation runs
is the identification workflow's job. Every layout comes from the model
spec's actuators and sensors (:class:`hil.layout.RigLayout`).
"""

import math
import dataclasses
from dataclasses import dataclass

import numba
import numpy as np
from threadpoolctl import threadpool_limits

from diag import sensor_set
from diag.ident.secondary_path import load_secondary_path, model_secondary_path
from drivers import DriverError, driver_class
from drivers.canbus import formats
from dsp import fxlms, histogram, hysteresis, ppf, safety, selfsense
from dsp.excitation import build_excitation, check_against_safety
from hil.config import (DAQ_SAMPLINGS, FIT_AMPLITUDES_V, PASS_HI_DEFAULT_HZ, PASS_HI_RATE_FRACTION, ConfigError,
                        fxlms_mu, link_watchdogs, selfsense_order, selfsense_pass_hi_hz, speed_range_rpm)
from hil.layout import RigLayout, displacement, true_stack
from hil.plausibility import frame_limits
from hil.recording_file import open_recording
from hil.plant import stack_charge_c
from hil.stack_stroke import STACK_FORCES
from hil.rig import (check_offsets, check_speed_program, controller_channels, model_rotor, plant_config, plant_rotor,
                     pin_specs, ppf_source, ppf_tuning, rig_layout, sim_test_unbalances)
from rt import loop
from rt.rings import Ring
from rt.shm_loop import run_shm_loop

FIT_PERIODS = 8  # sine periods in a fit's window at least (its first half skipped): 0.1 s at 80 Hz and above
FIT_MAX_RATE_FRACTION = 0.25  # a fit frequency's largest fraction of the loop rate (4 samples a period)


def stated_hysteresis(electrics, model, rate_hz, amplitudes_v=FIT_AMPLITUDES_V):
    """Ellipse table (or linear capacitance: the median of its capacitances) of a stack's *nominal* electrical
    model (hil.spec.StackElectrics), one row per sine amplitude of ``amplitudes_v`` (V, 0-peak; the config's
    ``[selfsense].fit_amplitudes_v``), fitted at its ``fit_frequency_hz`` (the IMS preset: 110 Hz, the
    anti-resonance of 2H where the thesis identified the permittivity) over max(0.1 s, FIT_PERIODS periods).
    ValueError naming the field when the frequency is above FIT_MAX_RATE_FRACTION of ``rate_hz``."""
    frequency = electrics.fit_frequency_hz
    if frequency > FIT_MAX_RATE_FRACTION * rate_hz:
        said = "" if electrics.fit_frequency_stated else " (not stated: the 1X at the middle of the speed range)"
        raise ValueError(f"[stack_electrics].fit_frequency_hz {frequency:g} Hz{said} is above {FIT_MAX_RATE_FRACTION:g} "
                         f"x the loop rate ({FIT_MAX_RATE_FRACTION * rate_hz:g} Hz): the ellipse cannot be fitted "
                         "there; state one in the stacks' band, e.g. at a stack's anti-resonance")
    t = np.arange(int(rate_hz * max(0.1, FIT_PERIODS / frequency))) / rate_hz
    runs = []
    for amplitude in amplitudes_v:
        deviation = amplitude * np.sin(2 * np.pi * frequency * t)
        charge = stack_charge_c(electrics, deviation, rate_hz)
        half = t.size // 2  # skip the first half: the play operators' initial loading
        runs.append((deviation[half:], charge[half:]))
    table, _ = hysteresis.fit_table(runs)
    if model == "linear":
        return hysteresis.HysteresisTable.linear(float(np.median(table.capacitance_f)))
    return table


@dataclass
class LoopSetup:
    """All arrays of one run, and what is needed to read them back.

    ``layout``: the rig's :class:`hil.layout.RigLayout` (ring columns, actuator names); ``lay``,
    ``ss``, ``pp``, ``fx``, ``sf``: the loop's named kernel arguments (:mod:`rt.loop`).
    """

    config: object
    driver: object
    rotor: object  # the model (hil.rotor.RotorModel) the loop believes
    layout: RigLayout
    plant: object  # sim only: hil.plant.PlantKernel (None over a link)
    plant_state: object
    frame: np.ndarray
    lay: loop.LoopLayout
    ss: object  # dsp.selfsense.SelfSensingBank
    pp: loop.PpfBank
    fx: loop.FxlmsSetup
    sf: loop.SafetyLayer
    timing: np.ndarray
    counters: np.ndarray
    histograms: np.ndarray
    sums: np.ndarray
    control: np.ndarray
    slots: np.ndarray
    ring: Ring
    chain: object  # the self-sensing chain of the first actuator (the filter is every actuator's)
    excitation: object = None  # dsp.excitation.Excitation
    unbalances_from_spec: bool = False  # sim: config.sim.unbalances are the plant spec's [[test_unbalances]]
    sensors_read: tuple = ()  # the spec sensors the tick reads (a sensor-fed PPF's): screened, required

    @property
    def is_link(self):
        """True when a bus driver feeds the loop (rt.loop.run_link_loop), False for the sim."""
        return self.plant is None

    @property
    def kernel(self):
        """The compiled loop: the sim's, the link drivers' (rings filled by I/O threads) or shared memory's."""
        if not self.is_link:
            return loop.run_loop
        return run_shm_loop if getattr(self.driver, "compiled_loop", None) == "shm" else loop.run_link_loop

    def kernel_args(self, rings=None):
        """The compiled loop's arguments; ``rings``: a link driver's rings in place of its own (prototypes)."""
        common = (self.lay, self.ss, self.pp, self.fx, self.sf, self.timing, self.counters, self.histograms, self.sums,
                  self.control, self.slots, self.excitation.signal, self.ring.data, self.ring.counter,
                  self.ring.consumed)
        if self.is_link:
            return (*(rings if rings is not None else self.driver.kernel_rings()), *common)
        return (self.plant, self.plant_state, self.frame, *common)

    def open_driver(self):
        """Open the driver where :func:`build` left it closed (``open_link=False``); ConfigError naming [driver]."""
        if not self.driver.is_open:
            _open(self.driver, self.config)

    def compile_kernel(self):
        """Compile the loop for these arguments (numba's cache loads it when warm; a minute or two cold). A link
        driver not yet opened is compiled for its rings' prototypes."""
        opened = not self.is_link or self.driver.is_open
        args = self.kernel_args() if opened else self.kernel_args(self.driver.kernel_ring_prototypes())
        self.kernel.compile(tuple(numba.typeof(a) for a in args))

    def set_slots(self, **values):
        """Sequence-locked update of parameter slots: ppf_on=(one bool per actuator), fxlms_on, mu, gamma,
        ppf_scale. ValueError (and the slots as they were) for PPF switched on for an actuator its sensor-fed
        bank feeds nothing."""
        names = {"fxlms_on": loop.S_FXLMS, "mu": loop.S_MU, "gamma": loop.S_GAMMA, "ppf_scale": loop.S_PPF_SCALE}
        if "ppf_on" in values:
            values["ppf_on"] = [bool(v) for v in values["ppf_on"]]
            blind = [a for a, on, g in zip(self.layout.actuators, values["ppf_on"], self.pp.sensor)
                     if on and g == loop.FED_NOTHING]
            if blind:
                raise ValueError(f"ppf_on: {', '.join(blind)}: PPF is fed a sensor per actuator and "
                                 f"{'it has' if len(blind) == 1 else 'they have'} none")
        self.slots[loop.S_SEQ] += 1
        for key, value in values.items():
            if key == "ppf_on":
                self.slots[loop.S_PPF:loop.S_PPF + self.layout.n_actuators] = [float(v) for v in value]
            else:
                self.slots[names[key]] = float(value)
        self.slots[loop.S_SEQ] += 1


def self_sensing_bank(config, rotor):
    """(chains per actuator, dsp.selfsense.SelfSensingBank): each actuator's chain from its nominal electrics and bearing."""
    rate = config.loop.rate_hz
    ss = config.selfsense
    fitted = {}
    chains = []
    try:
        for actuator in rotor.spec.actuators:
            if ss.capacitance_f:
                hyst = hysteresis.HysteresisTable(np.array(ss.amplitude_v), np.array(ss.capacitance_f),
                                                  np.array(ss.loss_angle_rad))
            else:
                if actuator.electrics not in fitted:  # one fit per distinct nominal model
                    fitted[actuator.electrics] = stated_hysteresis(actuator.electrics, ss.model, rate,
                                                                   ss.fit_amplitudes_v)
                hyst = fitted[actuator.electrics]
            stack = rotor.spec.stack_of(actuator.name)
            gain = ss.gain_m_per_c or 1.0 / (stack.n_d33_m_per_v * stack.stack_stiffness_n_per_m)
            chains.append(selfsense.SelfSensingParams.design(hyst, gain, rate, selfsense_order(config), ss.pass_lo_hz,
                                                             selfsense_pass_hi_hz(config)))
    except ValueError as error:
        raise ConfigError(f"[selfsense]: {error}") from None
    try:
        bank = selfsense.make_bank(chains)
    except ValueError as error:
        raise ConfigError(f"[selfsense]: {error}") from None
    return chains, bank


SENSOR_INPUTS = ("gauge_elongation", "gauge_compression", "sensor")  # PPF inputs read from a frame column


def ppf_bank(config, rotor, actuators):
    """The loop's rt.loop.PpfBank: the filter of :func:`hil.rig.ppf_tuning` for every actuator, each fed its
    elongation or, for ``compression``, that less n d33 times its band-passed voltage (``free_stroke_m_per_v``,
    0 for elongation); for the sensor inputs (SENSOR_INPUTS) the frame column of :func:`ppf_sensors` (every
    PPF actuator needs one: ConfigError naming those without; another actuator without one is fed nothing).
    Built in every mode, since the slots can switch PPF on during a run (bumplessly: the bank runs all along);
    a zero filter where no tuning is stated, and where the mode has no PPF and the stated one cannot be built
    at this rate (it is refused when PPF is the run's mode)."""
    tuning = ppf_tuning(config, rotor.spec)
    restarted = np.zeros(1, dtype=np.int64)
    zero = np.array([[0.0, 0.0, 0.0, 1.0, 0.0, 0.0]])

    def made(bank, free_stroke, sensor):
        sensor_state = np.full((actuators, 3), np.nan)
        sensor_state[:, loop.PS_LAST_OUT] = 0.0
        highpass = np.array(ppf.design_dc_block(ppf.SENSOR_HIGHPASS_HZ, config.loop.rate_hz))
        return loop.PpfBank(bank, ppf.make_state(bank, actuators), free_stroke, restarted, sensor, highpass,
                            sensor_state)

    self_sensed = np.full(actuators, loop.SELF_SENSED, dtype=np.int64)
    if tuning is None:
        return made(zero, np.zeros(actuators), self_sensed)
    try:
        bank = ppf.design_ppf(tuning.freq_hz, tuning.damping, tuning.gain_v_rad2_per_s2_m, config.loop.rate_hz)
    except ValueError as error:
        if "ppf" not in config.controller.mode:
            return made(zero, np.zeros(actuators), self_sensed)
        raise ConfigError(f"PPF ({ppf_source(config, rotor.spec)}): {error}") from None
    spec = rotor.spec
    compression = tuning.input.endswith("compression")
    free_stroke = np.array([spec.stack_of(a).n_d33_m_per_v if compression else 0.0 for a in spec.actuator_names])
    if tuning.input not in SENSOR_INPUTS:
        return made(bank, free_stroke, self_sensed)
    fed = ppf_sensors(rotor, tuning)
    missing = [a for a in controller_channels(config, rotor)[0] if a not in fed]
    if missing and "ppf" in config.controller.mode:
        if tuning.input == "sensor":
            way = "name one for each in the model spec's [ppf].sensors (ACTUATOR = \"SENSOR\")"
        else:
            way = "declare [[sensors]] kind = \"strain\", actuator = NAME"
        raise ConfigError(f"PPF ({ppf_source(config, rotor.spec)}) is fed {tuning.input}, a sensor per actuator: "
                          f"{', '.join(missing)} {'has' if len(missing) == 1 else 'have'} none in "
                          f"{spec.source or spec.name} ({way}, or feed PPF through the self-sensing chain with a "
                          "tuning derived for it: python tools/ppf_design.py SPEC prints one)")
    channels = rig_layout(rotor).frame_channels
    return made(bank, free_stroke, np.array([channels.index(fed[a]) if a in fed else loop.FED_NOTHING
                                             for a in spec.actuator_names], dtype=np.int64))


def ppf_sensors(rotor, tuning):
    """{actuator: the spec sensor its PPF filter reads} of a sensor input (SENSOR_INPUTS): each stack's strain
    gauge for gauge_*, [ppf].sensors for "sensor"; {} for a self-sensed input."""
    if tuning.input == "sensor":
        return dict(tuning.sensors)
    if tuning.input not in SENSOR_INPUTS:
        return {}
    layout = rig_layout(rotor)
    return {a: layout.strain_sensor_of(a).name for a in rotor.spec.actuator_names if layout.strain_sensor_of(a)}


def ppf_sensors_read(config, rotor):
    """The spec sensors (names) a run's PPF reads: those of its PPF actuators where the mode runs PPF on a
    sensor input, none otherwise (a tuning that cannot be stated is left to :func:`ppf_bank` to refuse)."""
    if "ppf" not in config.controller.mode:
        return ()
    try:
        tuning = ppf_tuning(config, rotor.spec)
    except ConfigError:
        return ()
    if tuning is None:
        return ()
    fed = ppf_sensors(rotor, tuning)
    return tuple(dict.fromkeys(fed[a] for a in controller_channels(config, rotor)[0] if a in fed))


def check_one_x_in_band(config):
    """ConfigError when the sim's speed program puts the 1X above the self-sensing band: the controllers act
    on the virtual displacement, which the band-pass would attenuate there. (On a link the speed is the
    rig's, not the config's, so only the sim is checked.)"""
    top_rpm = speed_range_rpm(config.sim)[1]
    upper_hz = selfsense_pass_hi_hz(config)
    if top_rpm / 60.0 > upper_hz:
        rate, top_hz = config.loop.rate_hz, top_rpm / 60.0
        derived = (f"or leave it 0 and run at {math.ceil(top_hz / PASS_HI_RATE_FRACTION):g} Hz or more, where the "
                   "band derived from the rate reaches it" if top_hz <= PASS_HI_DEFAULT_HZ else
                   f"the band derived from the rate stops at {PASS_HI_DEFAULT_HZ:g} Hz")
        if top_hz < rate / 2.2:
            remedy = (f"set [selfsense].pass_hi_hz between {top_hz:g} and {rate / 2.2:g} Hz (its stop edge "
                      f"1.1 x pass_hi_hz below half the rate), {derived}")
        else:  # no band edge at this rate holds it
            remedy = (f"no pass_hi_hz at {rate:g} Hz holds it (its stop edge 1.1 x pass_hi_hz must lie below half "
                      f"the rate): run at {math.ceil(top_hz * 2.2):g} Hz or more and set pass_hi_hz, {derived}")
        raise ConfigError(
            f"[selfsense]: the run's 1X reaches {top_hz:g} Hz ({top_rpm:g} rpm), above the self-sensing band's "
            f"upper edge pass_hi_hz = {upper_hz:g} Hz, so the controllers would act on an attenuated displacement; "
            + remedy)


def check_diagnosis_sensors(config, layout):
    """The channels (diag.sensor_set) ``[diagnosis].sensors`` names; ConfigError unless they are this rig's."""
    try:
        return sensor_set.select(config.diagnosis.sensors, layout.actuators, layout.sensors)
    except sensor_set.SensorSelectionError as error:
        raise ConfigError(f"[diagnosis].{error}") from None


def check_driver_carries(config, rotor, layout, channels, ppf_read=()):
    """ConfigError unless the driver's frames fill the spec sensors among ``channels`` (the live diagnosis's)
    and the sensors ``ppf_read`` (names) a sensor-fed PPF reads: a CAN or serial DAQ those its blocks
    carry (the driver made, not opened: its :meth:`drivers.base.Driver.filled_channels`), a replay those its
    recording holds values of; the sim and a shared-memory DAQ write whole frames. ``config``: with its
    watchdogs derived (a link driver needs them)."""
    # a spec sensor's ring column is its frame channel; a stack's reference true_NAME_m is true_stack_NAME_m
    references = {displacement("true", a): true_stack(a) for a in layout.actuators}
    wanted = [c.column for c in channels if not c.output.startswith("stack:") or c.column in references]
    groups = (("[diagnosis].sensors", wanted, None), ("PPF's sensors", list(ppf_read), ppf_sensor_hint))
    name = config.driver.name
    if not (wanted or ppf_read) or name in ("sim", "shm"):
        return
    if name == "replay":
        from drivers.replay import recorded_filled_channels

        try:
            filled = recorded_filled_channels(config.driver.recording, layout)
        except (OSError, ValueError):
            return  # an unreadable recording: opening the driver reports it, naming [driver]
        why = f"the recording {config.driver.recording} holds no value of"
    else:
        driver = make_driver(config, rotor, layout)
        try:
            filled = driver.filled_channels()
        except (OSError, ValueError):
            return  # a bad DBC file: opening the driver reports it, naming [driver]
        why = f"the {name} driver's blocks do not carry"
    if filled is None:
        return
    for what, columns, hint in groups:
        _refuse_missing(what, [column for column in columns if references.get(column, column) not in filled],
                        name, why, references, layout, hint and hint(config, rotor, ppf_read, name))


def ppf_sensor_hint(config, rotor, sensors, driver):
    """The way out of a link that does not carry a sensor-fed PPF's sensors, in words."""
    tuning = ppf_tuning(config, rotor.spec)
    carry = ("a replay needs a recording made with them" if driver == "replay" else
             f"a DAQ block carries them by their wire names: rt-layout --references {','.join(sensors)} --dbc FILE "
             "writes such a DBC for [driver].dbc")
    source = "the stacks' strain gauges" if tuning.input.startswith("gauge_") else "[ppf].sensors"
    return (f" (PPF ({ppf_source(config, rotor.spec)}) is fed {tuning.input}, from {source}: "
            f"{carry}; or feed it through the self-sensing chain with a tuning derived for it: python "
            "tools/ppf_design.py SPEC prints one, [controller] ppf_input, ppf_freq_hz, ppf_damping and ppf_gain "
            "state it)")


def _refuse_missing(what, missing, name, why, references, layout, hint=None):
    """check_driver_carries's ConfigError for the columns of ``what`` its driver does not fill; ``hint``: the way
    out in words (the diagnosis's by default)."""
    if not missing:
        return
    if hint is not None:
        raise ConfigError(f"{what}: {', '.join(missing)}: {why} {'it' if len(missing) == 1 else 'them'}{hint}")
    hint = ""
    if name != "replay":
        gauges = []  # a stack's reference comes with its strain gauge, if the spec has one
        for column in missing:
            if column in references:
                actuator = column[len("true_"):-len("_m")]
                gauge = layout.strain_sensor_of(actuator)
                gauges.append(f"{column} is {gauge.name}'s" if gauge else
                              f"the spec has no strain gauge on {actuator}")
        hint = (" (a DAQ block carries a spec sensor as NAME_m, a force sensor as NAME_n"
                + (f"; {', '.join(gauges)}" if gauges else "")
                + ": rt-layout --references NAMES --dbc FILE writes such a DBC for [driver].dbc)")
    raise ConfigError(f"{what}: {', '.join(missing)}: {why} "
                      f"{'it' if len(missing) == 1 else 'them'}{hint}")


def build(config, **kwargs):
    """A :class:`LoopSetup` ready to run; see :func:`_build` for the keyword arguments.

    All linear algebra of the build runs on one BLAS thread: with more, the
    degenerate (y, z) mode pairs come out rotated differently from run to run
    and the sim would no longer be bit-identical for one seed.
    """
    with threadpool_limits(limits=1):
        return _build(config, **kwargs)


def _build(config, pace=None, stall_tick=-1, stall_ns=0, virtual_compute_ns=5_000, inject_nan=None,
           inject_inf=None, inject_value=None, clear_tick=-1, open_link=True):
    """A :class:`LoopSetup` ready to run. ``pace``: 'fast', 'realtime' or 'virtual' (tests).

    A link driver (CAN, serial, replay) is checked, the loop compiled, then the driver opened (its I/O
    threads start streaming); ``open_link=False`` leaves it closed for :meth:`LoopSetup.open_driver`, so a
    caller can prepare more (rt.session: the diagnosis kernels, the recording) before samples flow.

    ``inject_nan=(tick, channel name)`` makes that frame channel read NaN at that tick,
    ``inject_inf`` the same with +Inf, ``inject_value=(tick, channel name, value)`` that value;
    ``clear_tick`` resets a latched fault at that tick, as :meth:`rt.runner.LoopRun.clear_fault`
    does (fault tests).
    """
    config = pin_specs(config)  # the specs as they are now, for everything built here (and what it records)
    rate = config.loop.rate_hz
    check_speed_program(config)  # before the FE model: it needs only the spec
    rotor = model_rotor(config)
    layout = rig_layout(rotor)
    live_channels = check_diagnosis_sensors(config, layout)  # the live diagnosis reads them: refused now, not after
    block = 1 if config.driver.name == "sim" else link_block_samples(config, rotor)
    if config.driver.name == "replay" and not config.safety.watchdog_ticks:
        # a replay bridges the gaps the recorded run bridged: its stale-input watchdog is the run's (a serial
        # run's 11 lets two lost blocks through; the replay's one-sample blocks alone would give 10)
        config = config.replace("safety", watchdog_ticks=recorded_watchdog_ticks(config.driver.recording))
    if config.driver.name == "replay":  # its frames are the recorded DAQ's: sampled as that run's were
        config = config.replace("driver", sampling=recorded_sampling(config.driver.recording))
        # and driven as that run's stacks were: its diagnosis reads their voltages as that run's did
        config = config.replace("diagnosis", stack_force=recorded_stack_force(config.driver.recording))
    stale_samples, link_watchdog_ms = link_watchdogs(config, block)
    # the run's config states the watchdogs it runs with (the drivers read them from it, a recording stores it)
    config = config.replace("safety", watchdog_ticks=stale_samples).replace("driver", watchdog_ms=link_watchdog_ms)
    sensors_read = ppf_sensors_read(config, rotor)
    check_driver_carries(config, rotor, layout, live_channels, sensors_read)
    unbalances_from_spec = False
    if config.driver.name == "sim":
        simulated = plant_rotor(config, rotor)
        # the run's config states the test unbalances it carries (the spec's default where it names none)
        unbalances, unbalances_from_spec = sim_test_unbalances(config.sim, simulated.spec)
        config = config.replace("sim", unbalances=unbalances)
        driver = open_driver(config, simulated, layout)
        plant, plant_state, frame = driver.kernel()
        delay_ticks = 1
    else:
        driver = None  # opened last: its I/O threads start only once everything else is valid
        plant = plant_state = frame = None
        delay_ticks = config.driver.command_delay_ticks or block
    # the run's config states the command's delay it ran with: a recording's diagnosis on the commands
    # (--voltages command) turns them into voltages with the same command path (hil.rig.command_path) the FxLMS
    # secondary path has
    config = config.replace("driver", command_delay_ticks=delay_ticks)

    # the plausible ranges of the frame the driver will deliver, before any driver opens its I/O threads
    try:
        limits = frame_limits(rotor.spec, layout.frame_channels if config.driver.name == "sim" else
                              layout.link_channels, read=sensors_read)
    except ValueError as error:
        raise ConfigError(f"[limits] of {rotor.spec.source or rotor.spec.name}: {error}") from None
    chains, ss_bank = self_sensing_bank(config, rotor)
    chain = chains[0]
    n = layout.n_actuators

    ctl = config.controller
    if ctl.mode != "off" and config.driver.name == "sim":
        check_one_x_in_band(config)
    ppf_names, fx_actuators, fx_sensors = controller_channels(config, rotor)
    pp = ppf_bank(config, rotor, n)

    start, stop, step = ctl.fxlms_grid_hz
    grid = np.arange(start, stop + step / 2, step)
    if config.sim.steps_rpm:
        speed = float(np.median(config.sim.steps_rpm))
    else:
        speed = config.sim.ramp_rpm[1] if config.sim.ramp_rpm else config.sim.speed_rpm
    if ctl.secondary_path:
        table = identified_secondary_path(ctl, fx_actuators, fx_sensors)
    else:
        table = model_secondary_path(rotor, chain, fx_actuators, fx_sensors, grid, speed, rate, delay_ticks)
    params = fxlms.FxlmsParams(mu=fxlms_mu(config), gamma=ctl.fxlms_gamma, normalized=True)
    fx = loop.FxlmsSetup(*fxlms.kernel_table(table), params.kernel_scalars(), params.harmonic, fxlms.make_state(table),
                         np.array(layout.indices(fx_actuators), dtype=np.int64),
                         np.array(layout.indices(fx_sensors), dtype=np.int64))

    try:
        safety_params = safety.SafetyParams(**dataclasses.asdict(config.safety), rate_hz=rate)
    except ValueError as error:
        raise ConfigError(f"[safety]: {error}") from None
    check_offsets(rotor, safety_params.offset_v)
    safety_state = safety.make_state(safety_params, n)
    safety.outputs(safety_state)[:] = safety_params.offset_v  # the sim starts at the operating point, stacks preloaded

    pace = pace or config.loop.pace
    modes = {"fast": loop.PACE_FAST, "realtime": loop.PACE_REALTIME, "virtual": loop.PACE_VIRTUAL}
    timing = np.zeros(loop.TIMING_SIZE, dtype=np.int64)
    timing[loop.T_MODE] = loop.PACE_LINK if plant is None else modes[pace]
    timing[loop.T_LINK_WATCHDOG_NS] = int(config.driver.watchdog_ms * 1e6)
    timing[loop.T_LINK_GIVE_UP_NS] = int(config.driver.give_up_s * 1e9)
    timing[loop.T_PERIOD] = int(round(1e9 / rate))
    timing[loop.T_SPIN] = int(config.loop.spin_us * 1e3)
    timing[loop.T_TICKS] = int(round(config.loop.duration_s * rate))
    timing[loop.T_STALL_TICK] = stall_tick
    timing[loop.T_STALL_NS] = stall_ns
    timing[loop.T_VIRTUAL_NS] = virtual_compute_ns
    timing[loop.T_SETTLE] = 4 * chain.charge_taps.shape[0]
    timing[loop.T_FXLMS_TICK] = int(round(ctl.fxlms_on_s * rate))
    timing[loop.T_INJECT_TICK] = -1
    timing[loop.T_CLEAR_TICK] = clear_tick
    try:
        excitation = build_excitation(config.excitation, rate, layout)
    except ValueError as error:
        raise ConfigError(str(error)) from None
    try:
        check_against_safety(excitation, rate, config.safety.slew_v_per_s, config.safety.window_v)
    except ValueError as error:
        raise ConfigError(f"[excitation]: {error}") from None
    timing[loop.T_EXCITE_TICK] = excitation.start_tick

    injections = [i for i in (inject_nan, inject_inf, inject_value) if i is not None]
    if len(injections) > 1:
        raise ConfigError("inject one of inject_nan, inject_inf and inject_value, not several")
    injection = injections[0] if injections else None
    if injection is not None:
        timing[loop.T_INJECT_TICK] = int(injection[0])
        timing[loop.T_INJECT_KIND] = (loop.INJECT_NAN if inject_nan is not None else
                                      loop.INJECT_INF if inject_inf is not None else loop.INJECT_VALUE)
        if inject_value is not None:
            timing[loop.T_INJECT_BITS] = np.array([float(inject_value[2])]).view(np.int64)[0]
        channels = driver.channels if driver is not None else layout.link_channels
        try:
            timing[loop.T_INJECT_CHANNEL] = list(channels).index(injection[1])
        except ValueError:
            raise ConfigError(f"cannot inject into {injection[1]!r}: channels are {', '.join(channels)}") from None
    opens_here = driver is None
    if opens_here:  # opened after the loop is compiled, below
        driver = make_driver(config, rotor, layout)
        if getattr(driver, "compiled_loop", None) == "shm":  # learns its channels on open, and warms its own loop
            _open(driver, config)
            opens_here = False
    slots = np.zeros(loop.slots_size(n))
    lay = loop.LoopLayout(driver_frame_index(driver, layout), layout.ring)
    setup = LoopSetup(
        config=config, driver=driver, rotor=rotor, layout=layout, plant=plant, plant_state=plant_state, frame=frame,
        lay=lay, ss=ss_bank, pp=pp, fx=fx,
        sf=loop.SafetyLayer(safety_params.kernel_params(), safety_state, limits),
        timing=timing, counters=np.zeros(loop.COUNTERS_SIZE, dtype=np.int64),
        histograms=np.zeros((2, histogram.HIST_BINS), dtype=np.int64), sums=np.zeros(loop.sums_size(n)),
        control=np.zeros(loop.CONTROL_SIZE, dtype=np.int64), slots=slots,
        ring=Ring(int(config.loop.ring_seconds * rate), len(layout.ring_columns), layout.ring_columns), chain=chain,
        excitation=excitation, unbalances_from_spec=unbalances_from_spec, sensors_read=sensors_read,
    )
    ppf_on = [a in ppf_names for a in layout.actuators] if "ppf" in ctl.mode else [False] * n
    setup.set_slots(ppf_on=ppf_on, fxlms_on="fxlms" in ctl.mode, mu=fxlms_mu(config), gamma=ctl.fxlms_gamma,
                    ppf_scale=1.0)
    if opens_here:  # a cold compile before the I/O threads start: no sample streams past the input ring before
        _check(driver, config)  # the first tick; what the link refuses, refused before the compile
        setup.compile_kernel()
        if open_link:
            _open(driver, config)
    return setup


def driver_frame_index(driver, layout):
    """The FrameIndex of the frames ``driver`` delivers: the sim frame, or the link frame."""
    if tuple(driver.channels) == layout.frame_channels:
        return layout.frame
    if tuple(driver.channels) == layout.link_channels:
        return layout.link_frame
    raise ConfigError(f"[driver] {type(driver).__name__}: its frame channels are not the rig's "
                      f"({', '.join(driver.channels)})")


def identified_secondary_path(ctl, actuators, sensors):
    """The FxLMS table of ``[controller].secondary_path``, checked against the controller's actuators and sensors."""
    try:
        identified = load_secondary_path(ctl.secondary_path)
    except ValueError as error:
        raise ConfigError(f"[controller].secondary_path: {error}") from None
    if identified.actuators != tuple(actuators) or identified.sensors != tuple(sensors):
        raise ConfigError(f"[controller].secondary_path {ctl.secondary_path}: identified for actuators "
                          f"{list(identified.actuators)} and sensors {list(identified.sensors)}, the FxLMS uses "
                          f"{list(actuators)} and {list(sensors)}")
    return identified.table


def _stored_config(path):
    """The config dict a recording stored, {} where it stored none or cannot be read (the replay driver then
    names what is wrong)."""
    try:
        return open_recording(path).config or {}
    except ValueError:
        return {}


def recorded_watchdog_ticks(path):
    """The stale-input watchdog a recording's run used (its stored config's ``[safety].watchdog_ticks``); 0 where
    it is not stated (a recording made before the watchdogs were derived) or cannot be read."""
    ticks = _stored_config(path).get("safety", {}).get("watchdog_ticks", 0)
    return int(ticks) if isinstance(ticks, int) and ticks > 0 else 0


def recorded_sampling(path):
    """How a recording's DAQ sampled (its stored config's ``[driver].sampling``, hil.config.DAQ_SAMPLINGS);
    "held" where it is not stated (every run before it was came from the sim or the fake DAQ, which hold) or
    the recording cannot be read."""
    sampling = _stored_config(path).get("driver", {}).get("sampling", "held")
    return sampling if sampling in DAQ_SAMPLINGS else "held"


def recorded_stack_force(path):
    """What drove a recording's stacks' force as its diagnosis takes it (its stored config's ``[diagnosis]
    stack_force``, else its ``[sim]`` one, as diag.recording.diagnosis_stack_force reads a config); "voltage"
    where neither is stated (every run before was voltage-driven) or the recording cannot be read."""
    stored = _stored_config(path)
    force = stored.get("diagnosis", {}).get("stack_force") or stored.get("sim", {}).get("stack_force", "voltage")
    return force if force in STACK_FORCES else "voltage"


def link_block_samples(config, rotor):
    """Samples per block of the configured link driver (the command's transport delay in lockstep)."""
    d = config.driver
    if d.name == "can":
        try:
            return formats(d.dbc, rotor.spec)[0].samples
        except (OSError, ValueError) as error:
            raise ConfigError(f"[driver].dbc: {error}") from None
    if d.name == "serial":
        return d.samples_per_block
    return 1  # shm: one sample per block  # replay: open loop, no plant behind it


def make_driver(config, rotor, layout):
    """The configured driver from its registry entry, not opened (ConfigError naming [driver] when it cannot be
    made). ``rotor``: the sim's plant model (its PlantConfig comes from hil.rig); ``layout``: the model's
    RigLayout."""
    name = config.driver.name
    try:
        plant = plant_config(config, rotor) if name == "sim" else None
        return driver_class(name).from_config(config, layout, plant)
    except ConfigError:
        raise  # names its own section ([sim]): not the driver's to prefix
    except (DriverError, ValueError) as error:
        raise ConfigError(f"[driver] {name}: {error}") from None


def open_driver(config, rotor, layout):
    """The configured driver (:func:`make_driver`) opened; ConfigError naming [driver] when it cannot be."""
    return _open(make_driver(config, rotor, layout), config)


def _open(driver, config):
    return _naming_driver(driver.open, config)


def _check(driver, config):
    """A link driver's :meth:`drivers.link.LinkDriver.check_configuration`."""
    _naming_driver(driver.check_configuration, config)


def _naming_driver(step, config):
    """``step()``, a driver's DriverError or ValueError as a ConfigError naming [driver]."""
    try:
        return step()
    except (DriverError, ValueError) as error:
        raise ConfigError(f"[driver] {config.driver.name}: {error}") from None
