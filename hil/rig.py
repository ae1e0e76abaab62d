"""The rig description a rig config names: the model, the plant, the layouts, the controllers' channels.

A rig config (:mod:`hil.config`) names rotor specs; this module turns them
into what every layer builds from: the model the loop believes
(:func:`model_rotor`, ``[model].spec``), the plant the simulator runs
(:func:`plant_rotor`, ``[sim].spec`` with the model's channels), the
layouts (:func:`model_layout`, :func:`rig_layout`), the controllers'
actuators and sensors by name (:func:`controller_channels`), the sim's
:class:`hil.plant.PlantConfig` (:func:`plant_config`) and the self-sensing
filter's response (:func:`chain_response`). Every problem is a
:class:`hil.config.ConfigError` naming the section.
"""

import numpy as np

from dsp import fir
from hil.config import ConfigError, selfsense_order, selfsense_pass_hi_hz, speed_range_rpm
from hil.layout import RigLayout
from hil.plant import (STABLE_MODE_FRACTION, Perturbation, PlantConfig, SensorNoise, SpeedProfile, Unbalance,
                       default_max_mode_hz, residual_unbalance)
from hil import spec_document
from hil.presets import resolve_spec
from hil.rotor import RotorModel
from hil.spec import PpfTuning, read_spec


def load_spec_file(name, where="[model].spec", config=None):
    """The validated RotorSpec of a preset name or spec path (ConfigError naming ``where``): the one ``config``
    keeps by value for ``name`` (:func:`pin_specs`) where it keeps one, else the file as it is now."""
    kept = None if config is None else config.kept_spec(name)
    try:
        return kept.spec() if kept is not None else read_spec(resolve_spec(name))
    except (FileNotFoundError, ValueError) as error:
        raise ConfigError(f"{where}: {error}") from None


def load_rotor(name, where="[model].spec", config=None):
    """The RotorModel of a preset name or spec path (ConfigError naming ``where``; ``config``: see
    :func:`load_spec_file`)."""
    spec = load_spec_file(name, where, config)
    try:
        return RotorModel(spec)
    except ValueError as error:
        raise ConfigError(f"{where}: {error}") from None


def pin_specs(config):
    """``config`` keeping its model and plant specs by value (hil.spec_document), captured from their files
    now unless it keeps them already: everything built from the result reads what the files said at this
    moment, and a recording keeps exactly that (:func:`rig_description`). ConfigError naming the section."""
    captured = []
    specs = [(config.model_spec, _model_where(config))]
    if config.driver.name == "sim":  # only the sim runs a plant: a rig's stale [sim].spec is never read
        specs.append((config.plant_spec, "[sim].spec"))
    for name, where in specs:
        if config.kept_spec(name) is None and all(d.name != name for d in captured):
            try:
                captured.append(spec_document.capture(name, resolve_spec(name)))
            except (FileNotFoundError, ValueError) as error:
                raise ConfigError(f"{where}: {error}") from None
    return config.with_specs(captured) if captured else config


def rig_description(config):
    """What a recording keeps of a config's specs: {"model_spec": the model file's TOML text, "specs":
    {"model": hil.spec_document.SpecDocument.as_dict}}, and the plant's alike ("plant_spec", "plant") where
    the sim ran one (``config`` pinned first: :func:`pin_specs`)."""
    config = pin_specs(config)
    model, plant = config.kept_spec(config.model_spec), config.kept_spec(config.plant_spec)
    kept = {"model_spec": model.text, "specs": {"model": model.as_dict()}}
    if config.driver.name == "sim":
        kept["plant_spec"] = plant.text
        kept["specs"]["plant"] = plant.as_dict()
    return kept


def _model_where(config):
    return "[model].spec" if config.model.spec else "[sim].spec"


def model_rotor(config):
    """The model the loop believes: the RotorModel of ``config.model_spec``."""
    return load_rotor(config.model_spec, _model_where(config), config)


def check_speed_program(config, spec=None):
    """ConfigError when the sim's speed program leaves the rig's operating speed range (hil.spec.RigLimits within
    the speed channel's coding): the model, the filters and a measured speed outside it are not the rig's.
    ``spec``: the model spec (hil.spec.RotorSpec), read from the config when not given."""
    if config.driver.name != "sim":
        return
    spec = spec if spec is not None else load_spec_file(config.model_spec, _model_where(config), config)
    low, high = spec.limits.speed_range_rpm(spec.adc)
    slowest, fastest = speed_range_rpm(config.sim)
    if slowest < low or fastest > high:
        limits = spec.limits
        binding = limits.speed_max_rpm if fastest > high else limits.speed_min_rpm
        source = (f"[limits] of {spec.source or spec.name}" if binding is not None and binding in (low, high) else
                  f"the [adc] speed coding of {spec.source or spec.name}")
        raise ConfigError(f"[sim]: the speed program reaches {fastest if fastest > high else slowest:g} rpm, outside "
                          f"the rig's operating range {low:g}..{high:g} rpm ({source})")


def model_layout(config):
    """The RigLayout of ``config.model_spec`` (no FE model is assembled: for names and columns only)."""
    spec = load_spec_file(config.model_spec, _model_where(config), config)
    try:
        return RigLayout.from_spec(spec)
    except ValueError as error:
        raise ConfigError(f"{_model_where(config)} {spec.name!r}: {error}") from None


def rig_layout(rotor):
    """The :class:`RigLayout` of a model (ConfigError when the spec has no actuators)."""
    try:
        return RigLayout.from_spec(rotor.spec)
    except ValueError as error:
        raise ConfigError(f"[model].spec {rotor.spec.name!r}: {error}") from None


def plant_rotor(config, model):
    """The simulated plant's RotorModel: the model itself, or [sim].spec with the model's channels."""
    if config.plant_spec == config.model_spec:
        return model
    plant = load_rotor(config.plant_spec, "[sim].spec", config)
    if not plant.actuator_names or not RigLayout.from_spec(plant.spec).same_channels(rig_layout(model)):
        raise ConfigError(f"[sim].spec {config.plant_spec!r} has other actuators or sensors than the model "
                          f"[model].spec {config.model_spec!r}: the plant must deliver the model's channels "
                          f"(plant: {', '.join(plant.actuator_names)}; model: {', '.join(model.actuator_names)})")
    for name in model.actuator_names:
        ours, theirs = model.spec.stack_of(name).offset_v, plant.spec.stack_of(name).offset_v
        if ours != theirs:
            raise ConfigError(f"[sim].spec {config.plant_spec!r}: actuator {name!r} operates at offset_v {theirs:g} V, "
                              f"the model at {ours:g} V: the DAQ's voltage coding and the loop need one operating point")
    return plant


def check_offsets(rotor, offset_v):
    """ConfigError unless every actuator of the model operates at ``offset_v`` ([safety].offset_v): the loop
    centres every command, and the safety layer every fault, on that one voltage."""
    for bearing in rotor.spec.active_bearings:
        if bearing.offset_v != offset_v:
            raise ConfigError(f"[safety].offset_v is {offset_v:g} V, active bearing {bearing.name!r} of the model "
                              f"operates at offset_v {bearing.offset_v:g} V: set them equal")
    for connection in rotor.spec.stack_connections:
        if connection.stack.offset_v != offset_v:
            raise ConfigError(f"[safety].offset_v is {offset_v:g} V, actuator {connection.name!r} of the model "
                              f"operates at offset_v {connection.stack.offset_v:g} V: set them equal")


def default_fxlms_actuators(rotor):
    """FxLMS's default actuators and sensors, in spec order: those at the first plane (as listed in ``nodes``)
    of the first active bearing that has any; without active bearings, the stack connections pushing the
    same node as the first one."""
    if not rotor.spec.active_bearings:
        first = rotor.spec.stack_connections[0].ends[0]
        return tuple(c.name for c in rotor.spec.stack_connections if c.ends[0] == first)
    bearing = rotor.spec.active_bearings[0]
    for plane in bearing.nodes:
        here = tuple(a.name for a in bearing.actuators if a.node == plane)
        if here:
            return here
    return ()


PPF_FIELDS = (("ppf_freq_hz", "freq_hz"), ("ppf_damping", "damping"), ("ppf_gain", "gain_v_rad2_per_s2_m"))


def ppf_tuning(config, spec):
    """The PPF filter the loop runs (hil.spec.PpfTuning): each [controller] field that is set (ppf_freq_hz,
    ppf_damping, ppf_gain not 0; ppf_input not ""), the model spec's ``[ppf]`` for the rest. None when
    neither states all three numbers and the run's mode has no PPF; ConfigError naming both places when it
    has."""
    ctl = config.controller
    stated = spec.ppf
    values = {}
    for mine, theirs in PPF_FIELDS:
        given = getattr(ctl, mine)
        values[theirs] = given if given != 0 else (getattr(stated, theirs) if stated else None)
    missing = [mine for mine, theirs in PPF_FIELDS if values[theirs] is None]
    if missing:
        if "ppf" not in ctl.mode:
            return None
        raise ConfigError(
            f"[controller].mode {ctl.mode!r} needs a PPF tuning: the model spec {spec.name!r} states no [ppf] "
            f"and [controller] leaves {', '.join(missing)} at 0; derive one from the model with python "
            "tools/ppf_design.py SPEC and state it as the spec's [ppf], or set [controller].ppf_freq_hz, "
            "ppf_damping and ppf_gain")
    values["input"] = ctl.ppf_input or (stated.input if stated else "elongation")
    values["sensors"] = stated.sensors if stated and values["input"] == "sensor" else ()
    if values["input"] == "sensor" and not values["sensors"]:
        if "ppf" not in ctl.mode:
            return None
        raise ConfigError(f"[controller].ppf_input \"sensor\" feeds each actuator the sensor the model spec's "
                          f"[ppf].sensors names, and {spec.name!r} names none: state them there "
                          "(sensors = {ACTUATOR = \"SENSOR\", ...})")
    return PpfTuning(**values)


def ppf_source(config, spec):
    """Where :func:`ppf_tuning`'s fields come from, in words: "the model spec's [ppf]", "[controller]" or
    "[controller] over the model spec's [ppf]"."""
    ctl = config.controller
    given = any(getattr(ctl, mine) != 0 for mine, _ in PPF_FIELDS) or bool(ctl.ppf_input)
    if not given:
        return "the model spec's [ppf]"
    return "[controller] over the model spec's [ppf]" if spec.ppf is not None else "[controller]"


def controller_channels(config, rotor):
    """(ppf actuators, fxlms actuators, fxlms sensors) by name, defaults filled in and checked against the model."""
    ctl = config.controller
    layout = rig_layout(rotor)
    ppf_names = ctl.ppf_actuators or layout.actuators
    fx_actuators = ctl.fxlms_actuators or default_fxlms_actuators(rotor)
    fx_sensors = ctl.fxlms_sensors or default_fxlms_actuators(rotor)
    for name, names in (("ppf_actuators", ppf_names), ("fxlms_actuators", fx_actuators),
                        ("fxlms_sensors", fx_sensors)):
        try:
            layout.indices(names, f"[controller].{name}")
        except ValueError as error:
            raise ConfigError(str(error)) from None
    return tuple(ppf_names), tuple(fx_actuators), tuple(fx_sensors)


def speed_profile(sim):
    if sim.steps_rpm:
        times, speeds = [0.0], [float(sim.steps_rpm[0])]
        for speed in sim.steps_rpm[1:]:
            times += [times[-1] + sim.dwell_s, times[-1] + sim.dwell_s + sim.transition_s]
            speeds += [speeds[-1], float(speed)]
        return SpeedProfile(tuple(times), tuple(speeds))
    if sim.ramp_rpm:
        start, end, seconds = sim.ramp_rpm
        return SpeedProfile.ramp(start, end, seconds)
    return SpeedProfile.constant(sim.speed_rpm)


def sim_test_unbalances(sim, spec):
    """The test unbalances the sim carries, as [sim].unbalances entries ({plane, gmm, deg}, floats), and
    whether they are ``spec``'s stated default (``[[test_unbalances]]``, taken where ``sim.unbalances`` is
    None) rather than the run's own."""
    if sim.unbalances is None:
        return tuple(u.as_dict() for u in spec.test_unbalances), True
    return tuple({"plane": u["plane"], "gmm": float(u["gmm"]), "deg": float(u.get("deg", 0.0))}
                 for u in sim.unbalances), False


def plant_config(config, rotor):
    """The PlantConfig of the sim: ``rotor`` the plant's model (:func:`plant_rotor`), [sim]'s speeds,
    unbalances, noise, perturbation and seed."""
    sim = config.sim
    fastest_rpm = max((sim.speed_rpm,) if not (sim.ramp_rpm or sim.steps_rpm) else
                      tuple(sim.steps_rpm) if sim.steps_rpm else tuple(sim.ramp_rpm[:2]))
    nyquist_hz = config.loop.rate_hz / 2.0
    if not fastest_rpm / 60.0 < nyquist_hz:
        raise ConfigError(f"[sim]: the fastest speed, {fastest_rpm:g} rpm, turns at {fastest_rpm / 60.0:g} Hz, not "
                          f"below half the loop rate ({nyquist_hz:g} Hz): its 1X would alias; at "
                          f"{config.loop.rate_hz:g} Hz the speed must stay below {60.0 * nyquist_hz:g} rpm")
    limit_hz = STABLE_MODE_FRACTION * config.loop.rate_hz
    if sim.max_mode_hz > limit_hz:
        raise ConfigError(f"[sim].max_mode_hz must be <= {STABLE_MODE_FRACTION:g} x [loop].rate_hz = {limit_hz:g} Hz "
                          f"(the plant's RK4 step is unstable above), got {sim.max_mode_hz:g}: lower it or raise the "
                          "rate")
    try:
        unbalances = tuple(Unbalance(u["plane"], u["gmm"], u["deg"]) for u in sim_test_unbalances(sim, rotor.spec)[0])
        residual = residual_unbalance(rotor, sim.residual_gmm, seed=sim.residual_seed) if sim.residual_gmm else ()
        return PlantConfig(
            rotor, speed=speed_profile(sim), unbalances=unbalances, residual_unbalances=residual,
            noise=SensorNoise(sensor_scale=sim.sensor_noise_scale) if sim.noise else SensorNoise.none(),
            perturb=Perturbation(sim.perturb_stiffness, sim.perturb_damping, sim.perturb_mass),
            seed=sim.seed, rate_hz=config.loop.rate_hz,
            max_mode_hz=sim.max_mode_hz or default_max_mode_hz(config.loop.rate_hz), truncated_modes=sim.truncated_modes,
            stack_force=sim.stack_force,
        )
    except ValueError as error:
        raise ConfigError(f"[sim]: {error}") from None


def chain_taps(config):
    """The self-sensing chain's filter as taps (band-pass, one sample of delay each side), from a rig config."""
    ss = config.selfsense
    return np.pad(fir.design_bandpass(config.loop.rate_hz, selfsense_order(config), ss.pass_lo_hz,
                                      selfsense_pass_hi_hz(config)), 1)


def command_delay_ticks(config):
    """Samples from a command to the plant the run had: the config's ``[driver].command_delay_ticks``, which
    every run's built config states (rt.build: 1 in the sim, one block over a link unless the rig sets it);
    1 where it is 0, a recording made before runs stated it: right for the sim's, and for a link's the half
    sample its diagnosis always had (its real delay, a block, was not recorded)."""
    return config.driver.command_delay_ticks or 1


def command_path(freq_hz, rate_hz, delay_ticks, amplifier_hz):
    """(transport, lag) at ``freq_hz`` of a command on its way to the stack: the sampled command acts
    ``delay_ticks`` samples after the sample it answers and is held over a sample (zero-order hold), so it
    lags the sample's time by ``delay_ticks - 0.5`` samples, e^(-j 2 pi f (delay - 0.5) / rate); then the
    amplifier's first-order lag 1 / (1 + j f / amplifier_hz). The one command-path model of the FxLMS
    secondary path (diag.ident.secondary_path) and of the diagnosis's voltage phasors (diag.recording)."""
    freq_hz = np.asarray(freq_hz, dtype=float)
    transport = np.exp(-2j * np.pi * freq_hz * (delay_ticks - 0.5) / rate_hz)
    return transport, 1.0 / (1.0 + 1j * freq_hz / amplifier_hz)


def measured_voltage_path(freq_hz, rate_hz, amplifier_hz):
    """Response (sample phasor / driving voltage's phasor) at ``freq_hz`` of a stack voltage sampled at the end of
    each held command (``[driver] sampling = "held"``): the amplifier's first-order lag, time constant
    tau = 1 / (2 pi amplifier_hz), solved over one sample T from a held command c gives u[k+1] = a u[k] + (1 - a) c[k]
    with a = exp(-T / tau), so the samples are c through (1 - a) z^-1 / (1 - a z^-1), while the voltage whose
    fundamental moves the structure is c through the command path of one sample's delay (:func:`command_path`).
    Their ratio: about half a sample late less the amplifier's lag, with the lag's sampled form besides
    (1.36 deg at 10000 rpm, 10 kHz, a 5 kHz amplifier, of which half a sample less the lag is 1.09; 4.1 deg at
    5 kHz)."""
    freq_hz = np.asarray(freq_hz, dtype=float)
    amplifier_hz = np.asarray(amplifier_hz, dtype=float)
    a = np.exp(-2.0 * np.pi * amplifier_hz / rate_hz)
    z_inverse = np.exp(-2j * np.pi * freq_hz / rate_hz)
    sampled = (1.0 - a) * z_inverse / (1.0 - a * z_inverse)
    transport, lag = command_path(freq_hz, rate_hz, 1, amplifier_hz)
    return sampled / (transport * lag)


HOLD_IMAGES = 20  # images each side of a frequency in hold_images: the IMS stack's sum within 0.014 deg at 2 kHz


def hold_images(freq_hz, rate_hz, amplifier_hz, images=HOLD_IMAGES):
    """(frequencies (2 images + 1,) Hz, weights (2 images + 1, actuators)) of a command held over each sample at
    ``rate_hz`` through each actuator's first-order amplifier (``amplifier_hz`` (actuators,)), seen in samples
    taken at the end of each hold (``[driver] sampling = "held"``): a channel with response H(f) to a stack's
    voltage reads sum_k H(f_k) w_k per volt of the voltage's fundamental as :func:`command_path` models it
    (the hold's phase, the amplifier's lag), at f_k = freq_hz + k rate_hz, k = -images..images, with
    w_k = zoh(f_k) lag(f_k) / (exp(-j pi f T) lag(f)), zoh(f) = (1 - exp(-j 2 pi f T)) / (j 2 pi f T): the
    hold's images alias back onto f (w_0 is the hold's sinc(pi f T), which command_path leaves out). A
    negative f_k is the conjugate of |f_k| (a real system)."""
    amplifier_hz = np.atleast_1d(np.asarray(amplifier_hz, dtype=float))
    period = 1.0 / rate_hz
    freqs = freq_hz + np.arange(-images, images + 1) * rate_hz
    w = 2.0 * np.pi * freqs
    zoh = (1.0 - np.exp(-1j * w * period)) / (1j * w * period)
    lag = 1.0 / (1.0 + 1j * freqs[:, None] / amplifier_hz[None, :])
    reference = np.exp(-1j * np.pi * freq_hz * period) / (1.0 + 1j * freq_hz / amplifier_hz)
    return freqs, zoh[:, None] * lag / reference[None, :]


def chain_response(config, freq_hz, taps=None):
    """Response of the self-sensing chain's filter (band-pass and delay) at ``freq_hz``, from a rig config
    (``taps``: :func:`chain_taps` of it, when the caller evaluates many frequencies: designing them is the cost)."""
    return fir.response(chain_taps(config) if taps is None else taps, freq_hz, config.loop.rate_hz)
