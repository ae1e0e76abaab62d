"""The diagnosis as a function: ``diagnose(case, reference)`` over two recordings or two lists of operating
points, the model it estimates with, and the result dict rt-diag prints (``rt-diag`` is a thin shell over it).

    from diag.api import diagnose
    result = diagnose("case.h5", "ref.h5")                 # the model the case recording kept
    result = diagnose("case.h5", "ref.h5", model="updated.toml")   # another spec (rt-identify update's)
    result["location"], result["located"], result["magnitude_gmm"], result["phase_deg"]

``sensors``: which measured channels (diag.sensor_set: ``virtual``, ``true``, spec sensor kinds or names,
comma-separated; a mix is weighed by the noise each states). ``voltages``: the voltage phasors the closed-loop
correction (eq. 5.36) subtracts the response to: the stack voltages the driver measured (``measured``, the
default) or the commands through the modelled command path (``command``).

With operating points (diag.phasors.OperatingPoint: the measured channels of ``sensors``, by default a
displacement per actuator, then a voltage per actuator) instead of paths, ``model`` is required: a spec name or path, a SpecDocument or a
hil.rotor.RotorModel, and no recording stands behind the points to check them against.
"""

from pathlib import Path

import numpy as np

from diag.phasors import OperatingPoint
from diag.pipeline import check_stack_force, diagnose_points
from diag.recording import DiagnosisInputError, channel_names, load_reference, phasor_points
from hil import spec_document
from hil.config import DAQ_SAMPLINGS, ConfigError
from hil.presets import resolve_spec
from hil.rig import model_layout, model_rotor, rig_layout
from hil.rotor import RotorModel


def given_model(spec):
    """The SpecDocument of ``--model SPEC`` (a preset or a TOML path), read now; DiagnosisInputError naming
    --model when it cannot be read or is no valid spec."""
    try:
        return spec_document.capture(spec, resolve_spec(spec))
    except (FileNotFoundError, ValueError) as error:  # the message names the file, or the presets there are
        raise DiagnosisInputError(f"--model: {error}") from None


def diagnosis_model(config, spec=None):
    """(RotorModel, {"spec", "sha256", "from"}) the diagnosis estimates with: the model spec the case recording
    kept (``config``: its recorded config), or ``spec`` (a SpecDocument from :func:`given_model`: an updated
    model), which must have the recording's actuators and sensors. DiagnosisInputError naming the rule."""
    if spec is None:
        kept = config.kept_spec(config.model_spec)
        return model_rotor(config), {"spec": config.model_spec, "sha256": None if kept is None else kept.sha256,
                                     "from": "kept in the case recording" if kept is not None else
                                     "read from its file as it is now (the recording kept no complete copy)"}
    try:
        rotor = model_rotor(config.replace("model", spec=spec.name).with_specs([spec]))
        recorded = model_layout(config)
        if not rig_layout(rotor).same_channels(recorded):
            raise DiagnosisInputError(
                f"--model {spec.name}: other actuators or sensors than the model the case was recorded with, "
                f"{config.model_spec!r} (actuators: recorded {', '.join(recorded.actuators)}; --model "
                f"{', '.join(rotor.actuator_names)})")
    except ConfigError as error:
        raise DiagnosisInputError(f"--model {spec.name}: {str(error).split(': ', 1)[-1]}") from None
    return rotor, {"spec": spec.name, "sha256": spec.sha256, "from": "given by --model"}


def diagnose(case, reference, model=None, method="wls", candidates="planes", sensors="virtual", revolutions=16,
             max_spread_rpm=10.0, closed_loop=False, two_unbalances=False, voltages="measured", sampling=None,
             stack_force=None):
    """The diagnosis result dict (see :func:`diag.pipeline.diagnose_points`) of ``case`` against
    ``reference``: two recordings (paths; the reference may be a saved reference, JSON), or two lists of
    operating points. ``model``: None, the spec the case recording kept; a spec name or path, or a
    SpecDocument (:func:`given_model`), another one with the recording's channels; with operating points it is
    required, and may be a RotorModel too. ``sampling``: how the DAQ of both recordings held and sampled
    (hil.config.DAQ_SAMPLINGS) instead of the [driver] sampling each stored (None: theirs; a saved JSON
    reference keeps its own; operating points carry theirs, ``held_at_hz``). ``stack_force``: what drove both
    runs' stacks' force, for the closed-loop correction (hil.stack_stroke.STACK_FORCES); None: each run's own
    (a recording's [diagnosis] stack_force, else its [sim] one: what its plant ran; a saved reference's; operating
    points carry theirs, ``stack_force``). The result holds
    the model it estimated with (``model``: ``spec``, ``sha256``, ``from``) and the case's ``sampling``.
    DiagnosisInputError names what cannot be diagnosed."""
    paths = [isinstance(x, (str, Path)) for x in (case, reference)]
    if not paths[0]:
        if paths[1]:
            raise DiagnosisInputError("case and reference must both be recordings (paths) or both operating points")
        return _diagnose_points(case, reference, model, method, candidates, closed_loop, two_unbalances, sensors,
                                voltages, stack_force)
    if not (model is None or isinstance(model, (str, Path, spec_document.SpecDocument))):
        raise DiagnosisInputError(f"model must be None, a spec name or path, or a SpecDocument for recordings, got "
                                  f"{type(model).__name__}")
    given = given_model(model) if isinstance(model, (str, Path)) else model  # before the recordings are read
    if sampling is not None and sampling not in DAQ_SAMPLINGS:
        raise DiagnosisInputError(f"sampling must be one of {', '.join(DAQ_SAMPLINGS)} or None, got {sampling!r}")
    check_stack_force(stack_force)
    case, dropped, config = phasor_points(case, sensors, revolutions, max_spread_rpm, voltages=voltages,
                                          sampling=sampling)
    settings = config.replace("diagnosis", sensors=sensors, window_revolutions=revolutions,
                              max_spread_rpm=max_spread_rpm, voltages=voltages,
                              closed_loop="on" if closed_loop else "off")
    reference, _ = load_reference(reference, settings, sampling=sampling)
    rotor, used = diagnosis_model(config, given)
    result = diagnose_points(rotor, case, reference, method=method, candidates=candidates,
                             closed_loop=closed_loop, two_unbalances=two_unbalances, sensors=sensors,
                             stack_force=stack_force)
    result.update(windows_dropped=dropped, sensors=sensors, voltages=voltages, model=used,
                  sampling=config.driver.sampling,
                  warnings=table_warnings(config.selfsense, case, len(result["channels"]), rotor.actuator_names,
                                          sensors, closed_loop))
    return result


BELOW_TABLE_FRACTION = 0.05  # a stack whose 1X is above this fraction of the table's first row is driven, not noise


def table_warnings(selfsense, case, measured, actuators, sensors, closed_loop):
    """[a warning] when a closed-loop diagnosis from the virtual displacements meets driven stacks whose 1X
    sits below the self-sensing's first ellipse row (``selfsense``: the case's [selfsense]), where the table
    holds that row and the chain reads the loop's slope at it (docs/diagnosis.md, "Who owns the closed-loop
    error": 4.35 % over the grid with the default 10 V row); [] otherwise. ``case``: its operating points,
    ``measured`` channels then a voltage per actuator."""
    if not closed_loop or "virtual" not in sensors.split(",") or selfsense.model != "ellipse" or not case:
        return []
    first_v = min(selfsense.amplitude_v or selfsense.fit_amplitudes_v)
    largest_v = np.max([np.abs(p.phasors[measured:]) for p in case], axis=0)  # each stack's largest 1X, V
    below = [(name, v) for name, v in zip(actuators, largest_v) if BELOW_TABLE_FRACTION * first_v < v < first_v]
    if not below:
        return []
    stacks = ", ".join(f"{name} {v:.2g} V" for name, v in below)
    return [f"driven stacks below the self-sensing table's first row ({first_v:g} V), which it holds there: "
            f"{stacks} of 1X; the closed-loop estimate from the virtual displacements may be a few percent off. "
            "Fit the table below them ([selfsense] fit_amplitudes_v; docs/diagnosis.md, \"Closed loop\")"]


def _diagnose_points(case, reference, model, method, candidates, closed_loop, two_unbalances, sensors, voltages,
                     stack_force):
    """:func:`diagnose` over operating points: the model given, nothing recorded to check it against."""
    if model is None:
        raise DiagnosisInputError("operating points carry no model: give model= (a spec, a SpecDocument or a "
                                  "RotorModel)")
    if not isinstance(model, (str, Path, spec_document.SpecDocument, RotorModel)):
        raise DiagnosisInputError(f"model must be a spec name or path, a SpecDocument or a RotorModel, got "
                                  f"{type(model).__name__}")
    if isinstance(model, RotorModel):
        rotor, used = model, {"spec": model.spec.name, "sha256": None, "from": "given as a model"}
    else:
        document = given_model(model) if isinstance(model, (str, Path)) else model
        try:
            rotor = RotorModel(document.spec())
        except ValueError as error:
            raise DiagnosisInputError(f"model: {error}") from None
        used = {"spec": document.name, "sha256": document.sha256, "from": "given"}
    case, reference = list(case), list(reference)
    measured = channel_names(sensors, rotor.actuator_names, rotor.spec.sensors,
                             voltages)[:-len(rotor.actuator_names)]  # refuses a voltages that is neither
    width = len(measured) + len(rotor.actuator_names)
    wrong = [p for p in case + reference if not isinstance(p, OperatingPoint) or np.shape(p.phasors) != (width,)]
    if wrong:
        raise DiagnosisInputError(f"every operating point must be a diag.phasors.OperatingPoint of {width} phasors "
                                  f"(sensors {sensors!r}: {', '.join(measured)}; then a voltage per actuator of the "
                                  f"model {used['spec']!r}: {', '.join(rotor.actuator_names)})")
    result = diagnose_points(rotor, case, reference, method=method, candidates=candidates,
                             closed_loop=closed_loop, two_unbalances=two_unbalances, sensors=sensors,
                             stack_force=stack_force)
    result.update(windows_dropped=None, sensors=sensors, voltages=voltages, model=used, warnings=[])
    return result
