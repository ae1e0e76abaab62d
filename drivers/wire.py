"""Sample blocks on the wire: N samples of C channels as scaled integers, a sequence counter, a sample index.

One block (little-endian)::

    offset  size  field
    0       2     seq            uint16, +1 per block, wraps at 65536
    2       1     samples        uint8, N
    3       1     channels       uint8, C
    4       4     first_sample   uint32, the DAQ's sample index of the first sample, wraps at 2**32
    8       N*C*w counts         int16 (w = 2) or int32 (w = 4), sample-major: s0c0 s0c1 ... s1c0 ...
    ...     4     crc32          CRC-32 (zlib) of everything before it; CAN only (CAN has no sequence
                                 numbers or end-to-end check of its own; MAVLink 2 brings its own CRC)

A channel's physical value is ``offset + scale * count``. Encoding refuses
values a count cannot hold (naming the channel and its range) rather than
clip them: a clipped actuator command is a silent lie. See docs/wire-formats.md.
"""

import struct
import zlib
from dataclasses import dataclass

import numpy as np

HEADER = struct.Struct("<HBBI")
CRC = struct.Struct("<I")
COUNT_TYPES = {2: np.dtype("<i2"), 4: np.dtype("<i4")}


class WireError(ValueError):
    """A block that cannot be encoded or decoded; the message says which rule it broke."""


class WireFormatError(WireError):
    """Wrong length or header for this format."""


class WireCrcError(WireError):
    """The CRC over the block does not match: corrupted in transit."""


class WireRangeError(WireError):
    """A value outside what its channel's counts can represent, or not finite."""


@dataclass(frozen=True)
class ChannelCoding:
    """Physical value = offset + scale * count (scale in physical units per count)."""

    name: str
    scale: float
    offset: float = 0.0


@dataclass(frozen=True)
class BlockFormat:
    """``samples`` per block of the ``channels`` (ChannelCoding tuple), ``count_bytes`` 2 or 4, ``crc`` trailer."""

    channels: tuple
    samples: int
    count_bytes: int = 2
    crc: bool = True

    def __post_init__(self):
        if not 1 <= self.samples <= 255:
            raise WireFormatError(f"samples per block must lie in 1..255, got {self.samples}")
        if not 1 <= len(self.channels) <= 255:
            raise WireFormatError(f"channels per block must lie in 1..255, got {len(self.channels)}")
        if self.count_bytes not in COUNT_TYPES:
            raise WireFormatError(f"count_bytes must be 2 or 4, got {self.count_bytes}")
        for c in self.channels:
            if not (np.isfinite(c.scale) and c.scale > 0 and np.isfinite(c.offset)):
                raise WireFormatError(f"channel {c.name!r}: scale must be finite and > 0, offset finite")

    @property
    def size_bytes(self):
        return HEADER.size + self.samples * len(self.channels) * self.count_bytes + (CRC.size if self.crc else 0)

    @property
    def names(self):
        return tuple(c.name for c in self.channels)

    def limits(self):
        """(low, high) physical range per channel, (C,) each."""
        info = np.iinfo(COUNT_TYPES[self.count_bytes])
        scale = np.array([c.scale for c in self.channels])
        offset = np.array([c.offset for c in self.channels])
        return offset + scale * info.min, offset + scale * info.max

    def encode(self, values, seq, first_sample):
        """bytes of one block of ``values`` (samples, channels) in physical units."""
        values = np.asarray(values, dtype=np.float64)
        if values.shape != (self.samples, len(self.channels)):
            raise WireFormatError(f"values must have shape ({self.samples}, {len(self.channels)}), got {values.shape}")
        scale = np.array([c.scale for c in self.channels])
        offset = np.array([c.offset for c in self.channels])
        counts = np.round((values - offset) / scale)
        info = np.iinfo(COUNT_TYPES[self.count_bytes])
        bad = ~np.isfinite(counts) | (counts < info.min) | (counts > info.max)
        if bad.any():
            sample, channel = np.argwhere(bad)[0]
            low, high = self.limits()
            raise WireRangeError(f"channel {self.channels[channel].name!r} sample {sample}: {float(values[sample, channel])!r} "
                                 f"outside [{low[channel]:g}, {high[channel]:g}]")
        body = HEADER.pack(seq & 0xFFFF, self.samples, len(self.channels), first_sample & 0xFFFFFFFF) + \
            counts.astype(COUNT_TYPES[self.count_bytes]).tobytes()
        return body + CRC.pack(zlib.crc32(body)) if self.crc else body

    def decode(self, data):
        """(seq, first_sample, values (samples, channels) physical) of one block's bytes."""
        data = bytes(data)
        if len(data) != self.size_bytes:
            raise WireFormatError(f"a block is {self.size_bytes} bytes, got {len(data)}")
        if self.crc:
            (expected,) = CRC.unpack_from(data, len(data) - CRC.size)
            if zlib.crc32(data[:-CRC.size]) != expected:
                raise WireCrcError("CRC-32 mismatch: the block was corrupted")
        seq, samples, channels, first_sample = HEADER.unpack_from(data)
        if (samples, channels) != (self.samples, len(self.channels)):
            raise WireFormatError(f"block says {samples} samples x {channels} channels, "
                                  f"the format has {self.samples} x {len(self.channels)}")
        end = HEADER.size + self.samples * channels * self.count_bytes
        counts = np.frombuffer(data[HEADER.size:end], dtype=COUNT_TYPES[self.count_bytes])
        scale = np.array([c.scale for c in self.channels])
        offset = np.array([c.offset for c in self.channels])
        return seq, first_sample, offset + scale * counts.reshape(self.samples, channels).astype(np.float64)
