"""The CAN frames of the sample blocks, described in a DBC file (cantools): the DBC is the single source.

``drivers/dbc/ims_daq.dbc`` describes the IMS rig's two CAN FD frames,
DAQ_BLOCK (2 samples of 12 input channels) and COMMAND_BLOCK (2 samples of
the four stack voltages), signal by signal with scale, offset and unit, so
any CAN tool (cantools, SavvyCAN, CANalyzer) decodes a bus trace. The
:class:`drivers.wire.BlockFormat` a driver encodes with is derived from it,
and the derivation checks that the DBC lays the signals out as the block
format does (docs/wire-formats.md). Needs cantools.
"""

import re
from pathlib import Path

from drivers.wire import HEADER, BlockFormat, ChannelCoding, WireFormatError

IMS_DBC = Path(__file__).with_name("dbc") / "ims_daq.dbc"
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
