"""The CAN frames of the sample blocks, described in a DBC file (cantools): the DBC is the single source.

A rig's two CAN FD frames are DAQ_BLOCK (samples of the input channels) and
COMMAND_BLOCK (samples of one voltage per actuator), signal by signal with
scale, offset and unit, so any CAN tool (cantools, SavvyCAN, CANalyzer)
decodes a bus trace. :func:`generate_dbc` writes them from the rig
description (the voltage and current of every actuator, angle, speed, zero
mark, and the strain gauges asked for; as many samples as fit a frame);
``drivers/dbc/ims_daq.dbc`` is what it writes for the IMS preset (2 samples
of 12 channels, the strain gauge of 2H; a test keeps the two equal). The
:class:`drivers.wire.BlockFormat` a driver encodes with is derived from the
DBC, the derivation checks that the DBC lays the signals out as the block
format does, and :func:`check_against_layout` that its channels are the
rig's (docs/wire-formats.md). Needs cantools.
"""

import re
from pathlib import Path

from drivers.budget import fd_length
from drivers.wire import CRC, HEADER, BlockFormat, ChannelCoding, WireFormatError
from hil import layout as names

IMS_DBC = Path(__file__).with_name("dbc") / "ims_daq.dbc"
INPUT_FRAME_ID, COMMAND_FRAME_ID = 256, 257
CAN_FD_BYTES = 64
# Channel codings (physical = offset + scale * int16 count): the rig description's ADC model (hil.spec.AdcModel).
DBC_UNITS = {"1": ""}  # a count has no unit in a DBC
HEADER_SIGNALS = (("seq", 0, 16), ("samples", 16, 8), ("channels", 24, 8), ("first_sample", 32, 32))
SAMPLE_SIGNAL = re.compile(r"^s(\d+)_(.+)$")


def load_database(path=IMS_DBC):
    """The cantools database of a DBC file."""
    import cantools

    return cantools.database.load_file(str(path))


def block_format(message):
    """The BlockFormat of a cantools message laid out as a sample block; WireFormatError names what differs."""
    by_name = {s.name: s for s in message.signals}
    for name, start, length in HEADER_SIGNALS:
        signal = by_name.get(name)
        if signal is None or (signal.start, signal.length, signal.byte_order) != (start, length, "little_endian"):
            raise WireFormatError(f"{message.name}: header signal {name!r} must be bits {start}..{start + length - 1}, "
                                  "little-endian")
    samples = {}
    for signal in message.signals:
        match = SAMPLE_SIGNAL.match(signal.name)
        if match:
            samples.setdefault(int(match.group(1)), []).append(signal)
    if not samples or sorted(samples) != list(range(len(samples))):
        raise WireFormatError(f"{message.name}: sample signals must be s0_..., s1_..., without gaps")
    first = samples[0]
    channels = tuple(ChannelCoding(SAMPLE_SIGNAL.match(s.name).group(2), float(s.scale), float(s.offset)) for s in first)
    width = first[0].length
    if width not in (16, 32) or any(s.length != width or not s.is_signed for s in message.signals
                                    if SAMPLE_SIGNAL.match(s.name)):
        raise WireFormatError(f"{message.name}: every sample signal must be a signed 16- or 32-bit count")
    bit = 8 * HEADER.size
    for index in range(len(samples)):
        names = [SAMPLE_SIGNAL.match(s.name).group(2) for s in samples[index]]
        if names != [c.name for c in channels]:
            raise WireFormatError(f"{message.name}: sample {index} has channels {names}, sample 0 has "
                                  f"{[c.name for c in channels]}")
        for signal, coding in zip(samples[index], channels):
            if signal.start != bit or (float(signal.scale), float(signal.offset)) != (coding.scale, coding.offset):
                raise WireFormatError(f"{message.name}: {signal.name} must start at bit {bit} with the scale and "
                                      "offset of sample 0")
            bit += width
    crc = by_name.get("crc32")
    if crc is not None and (crc.start, crc.length) != (bit, 32):
        raise WireFormatError(f"{message.name}: crc32 must follow the counts at bit {bit}")
    layout = BlockFormat(channels, samples=len(samples), count_bytes=width // 8, crc=crc is not None)
    if layout.size_bytes > message.length:
        raise WireFormatError(f"{message.name}: a block of {layout.size_bytes} bytes exceeds the frame's {message.length}")
    return layout


def channel_codings(spec, references=()):
    """(input codings, command codings) of a rig (hil.spec.RotorSpec): every actuator's voltage and current,
    the encoder angle, speed and zero mark, then ``references`` (names of spec sensors, each carried by its
    wire name :meth:`hil.layout.RigLayout.wire_name`, ``NAME_m`` or ``NAME_n`` for a force; a strain gauge
    is also its stack's reference elongation); the commands one voltage per actuator."""
    layout = names.RigLayout.from_spec(spec)

    def coding(name):
        return ChannelCoding(name, *layout.adc_coding(name))

    inputs = [coding(names.voltage(a)) for a in layout.actuators] + [coding(names.current(a)) for a in layout.actuators]
    inputs += [coding("angle_rad"), coding("speed_rpm"), coding("zero_mark")]
    sensors = {x.name: x for x in spec.sensors}
    for name in references:
        if name not in sensors:
            raise WireFormatError(f"reference {name!r} is not a sensor of the spec "
                                  f"(sensors: {', '.join(sensors) or 'none'})")
        inputs.append(coding(layout.wire_name(sensors[name])))
    if len(set(references)) != len(references):
        raise WireFormatError(f"references name a sensor twice: {', '.join(references)}")
    commands = [coding(names.command(a)) for a in layout.actuators]
    return tuple(inputs), tuple(commands)


def default_references(spec):
    """The strain gauge of the first actuator, if it has one: the reference identification uses."""
    first = spec.actuator_names[0]
    return tuple(x.name for x in spec.sensors if x.kind == "strain" and x.actuator == first)[:1]


def rig_formats(spec, samples, references=None, crc=True):
    """(input, command) BlockFormats of a rig with ``samples`` per block: :func:`channel_codings` with
    ``references`` (default :func:`default_references`); any size (a link checks its own limit)."""
    references = default_references(spec) if references is None else tuple(references)
    inputs, commands = channel_codings(spec, references)
    return BlockFormat(inputs, samples, crc=crc), BlockFormat(commands, samples, crc=crc)


def most_samples(channels, frame_bytes=CAN_FD_BYTES, count_bytes=2, crc=True):
    """The most samples of ``channels`` codings a block of at most ``frame_bytes`` holds (0: not even one)."""
    room = frame_bytes - HEADER.size - (CRC.size if crc else 0)
    return max(room // (len(channels) * count_bytes), 0)


def generate_dbc(spec, samples=None, references=None, version=None):
    """DBC text of a rig's DAQ_BLOCK and COMMAND_BLOCK (CAN FD): see the module docstring.

    ``samples``: per block (default: as many as fit 64 bytes); ``references``: strain sensors carried
    (default :func:`default_references`). WireFormatError when one sample does not fit a frame.
    """
    references = default_references(spec) if references is None else tuple(references)
    inputs, commands = channel_codings(spec, references)
    fit = min(most_samples(inputs), most_samples(commands))
    if fit < 1:
        raise WireFormatError(f"one sample of {len(inputs)} channels does not fit a {CAN_FD_BYTES}-byte CAN FD "
                              f"frame: carry fewer reference sensors, or use another link")
    samples = fit if samples is None else int(samples)
    if not 1 <= samples <= fit:
        raise WireFormatError(f"{samples} samples per block do not fit a CAN FD frame: at most {fit} of "
                              f"{len(inputs)} channels")
    daq, command = rig_formats(spec, samples, references)
    version = version or f"rotorsense-{_slug(spec.name)}-daq-1"
    lines = [f'VERSION "{version}"', "", "NS_ :", "", "BS_:", "", "BU_: DAQ RIG_PC", ""]
    for frame_id, name, sender, block in ((INPUT_FRAME_ID, "DAQ_BLOCK", "DAQ", daq),
                                          (COMMAND_FRAME_ID, "COMMAND_BLOCK", "RIG_PC", command)):
        length = fd_length(block.size_bytes)
        lines.append(f"BO_ {frame_id} {name}: {length} {sender}")
        lines += [f' SG_ {signal} : {start}|{bits}@1+ (1,0) [0|{2 ** bits - 1}] "" Vector__XXX'
                  for signal, start, bits in HEADER_SIGNALS]
        bit = 8 * HEADER.size
        for sample in range(block.samples):
            for coding in block.channels:
                low, high = coding.offset + coding.scale * -32768, coding.offset + coding.scale * 32767
                unit = DBC_UNITS.get(names.unit(coding.name), names.unit(coding.name))
                lines.append(f" SG_ s{sample}_{coding.name} : {bit}|16@1- ({coding.scale!r},{coding.offset!r}) "
                             f'[{low!r}|{high!r}] "{unit}" Vector__XXX')
                bit += 16
        lines.append(f' SG_ crc32 : {bit}|32@1+ (1,0) [0|4294967295] "" Vector__XXX')
        lines.append("")
    lines.append('CM_ "rotorsense sample blocks (docs/wire-formats.md): seq, samples, channels, first_sample, then the '
                 'counts sample-major, then CRC-32 (zlib) of the bytes before it.";')
    lines.append(f'CM_ BO_ {INPUT_FRAME_ID} "DAQ to rig PC: {samples} samples of the {len(inputs)} input channels of the '
                 f'{spec.name} ({daq.size_bytes} of {fd_length(daq.size_bytes)} bytes).";')
    lines.append(f'CM_ BO_ {COMMAND_FRAME_ID} "Rig PC to DAQ: {samples} samples of the {len(commands)} stack voltage '
                 f'commands ({command.size_bytes} of {fd_length(command.size_bytes)} bytes).";')
    lines += ['BA_DEF_ BO_ "VFrameFormat" ENUM "StandardCAN","ExtendedCAN",' + ",".join(['"reserved"'] * 12)
              + ',"StandardCAN_FD","ExtendedCAN_FD";', 'BA_DEF_DEF_ "VFrameFormat" "StandardCAN";',
              f'BA_ "VFrameFormat" BO_ {INPUT_FRAME_ID} 14;', f'BA_ "VFrameFormat" BO_ {COMMAND_FRAME_ID} 14;']
    return "\n".join(lines) + "\n"


def load_dbc_text(text):
    """The cantools database of DBC text (a generated DBC needs no file)."""
    import cantools

    return cantools.database.load_string(text, "dbc")


def check_against_layout(input_format, command_format, layout, wire=True):
    """WireFormatError unless the blocks carry a rig's channels: every input channel has a place in the link
    frame (hil.layout.RigLayout.block_target), no two fill one frame channel, the voltage and current of every
    actuator, the angle, speed and zero mark are there, and the command block is one voltage per actuator in the
    rig's order.
    ``wire``: the channels go by their wire names (a DBC's; False: by their frame names, a replay's)."""
    filled = {}
    for name in input_format.names:
        targets = layout.block_target(name, wire=wire)
        if not targets:
            raise WireFormatError(f"DAQ_BLOCK channel {name!r} is not a channel of the rig (actuators "
                                  f"{', '.join(layout.actuators)}; spec sensors as NAME_m, a force sensor as "
                                  "NAME_n)")
        for target in targets:
            if target in filled:
                raise WireFormatError(f"DAQ_BLOCK channels {filled[target]!r} and {name!r} both fill {target!r}")
            filled[target] = name
    needed = [names.voltage(a) for a in layout.actuators] + [names.current(a) for a in layout.actuators] + \
        ["angle_rad", "speed_rpm", "zero_mark"]
    missing = [name for name in needed if name not in input_format.names]
    if missing:
        raise WireFormatError(f"DAQ_BLOCK lacks {missing[0]!r}: the loop needs every actuator's voltage and "
                              "current, the angle, the speed and the zero mark")
    if command_format.names != layout.command_channels:
        raise WireFormatError(f"COMMAND_BLOCK carries {list(command_format.names)}, the rig's actuators need "
                              f"{list(layout.command_channels)}")


def _slug(text):
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")
