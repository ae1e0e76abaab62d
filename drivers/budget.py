"""Link capacity and the bus budget check: refuse a configuration the link cannot carry, with the numbers.

Frame costs, bits on the bus (11-bit identifiers; "worst" = maximal bit stuffing):

- classic CAN, 8 data bytes: SOF 1, identifier 11, RTR, IDE, r0, DLC 4,
  data 64, CRC 15 (98 bits that can be stuffed, up to 24 stuff bits), CRC
  delimiter, ACK slot and delimiter, EOF 7, intermission 3: 111 to 135 bits,
  7 407 to 9 009 frames/s at 1 Mbit/s.
- CAN FD, 64 data bytes, bit-rate switch: at the arbitration rate SOF,
  identifier, RRS, IDE, FDF, res, BRS (17 bits, up to 4 stuff bits) and
  CRC delimiter, ACK 2, EOF 7, intermission 3 (13); at the data rate ESI,
  DLC 4, data 512 (517 bits, up to 129 stuff bits), stuff count 4 and CRC 21
  with 7 fixed stuff bits: 139.8 to 169.6 us, 5 896 to 7 153 frames/s at
  1 / 5 Mbit/s.
- serial, 8N1: 10 bits per byte; MAVLink 2 costs 12 bytes of framing per
  message (unsigned), so 921 600 baud carries 92 160 bytes/s, 9.2 per 100 us.
"""

from dataclasses import dataclass

MAVLINK2_FRAMING_BYTES = 12
MAVLINK2_MAX_PAYLOAD = 255
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


class BudgetError(ValueError):
    """The configuration does not fit the link; the message gives what it needs and what the link carries."""


def can_classic_frame_bits(data_bytes=8, worst_case=True):
    """Bits of one classic CAN frame."""
    if not 0 <= data_bytes <= 8:
        raise ValueError(f"classic CAN carries 0..8 data bytes, got {data_bytes}")
    stuffable = 19 + 8 * data_bytes + 15  # SOF .. end of CRC
    return stuffable + 10 + 3 + ((stuffable - 1) // 4 if worst_case else 0)


def can_fd_frame_time_s(arbitration_bps, data_bps, data_bytes=64, worst_case=True):
    """Seconds on the bus of one CAN FD frame with bit-rate switch."""
    if data_bytes not in FD_LENGTHS:
        raise ValueError(f"CAN FD carries {', '.join(map(str, FD_LENGTHS))} data bytes, got {data_bytes}")
    crc_bits = 17 if data_bytes <= 16 else 21
    header, trailer = 17, 13
    dynamic = 1 + 4 + 8 * data_bytes  # ESI, DLC, data
    fixed = 4 + crc_bits + (4 + crc_bits + 3) // 4  # stuff count, CRC, fixed stuff bits
    slow = header + trailer + ((header - 1) // 4 if worst_case else 0)
    fast = dynamic + fixed + (dynamic // 4 if worst_case else 0)
    return slow / arbitration_bps + fast / data_bps


def serial_bytes_per_s(baud, bits_per_byte=10):
    return baud / bits_per_byte


@dataclass(frozen=True)
class Budget:
    """What a direction needs and what the link carries, in one unit, and the text of both."""

    link: str
    needed: float
    capacity: float
    unit: str

    @property
    def utilisation(self):
        return self.needed / self.capacity

    def describe(self):
        return f"needs {_human(self.needed)} {self.unit}, {self.link} carries {_human(self.capacity)} {self.unit}"


def check(budget, headroom=0.8):
    """Raise :class:`BudgetError` unless ``needed <= headroom * capacity``; returns the budget."""
    if not 0 < headroom <= 1:
        raise ValueError(f"headroom must lie in (0, 1], got {headroom}")
    if budget.needed > headroom * budget.capacity:
        raise BudgetError(f"{budget.describe()} (at most {headroom:.0%} of it may be used)")
    return budget


def can_budget(block_bytes_each_way, blocks_per_s_each_way, arbitration_bps=1_000_000, data_bps=5_000_000,
               fd=True):
    """Frames/s the blocks need (inputs and commands share the bus) against what the bus carries."""
    limit = 64 if fd else 8
    for size in block_bytes_each_way:
        if size > limit:
            raise BudgetError(f"a {size}-byte block does not fit one {'CAN FD' if fd else 'classic CAN'} frame "
                              f"({limit} bytes): use fewer samples or channels per block")
    needed_s = 0.0
    for size, rate in zip(block_bytes_each_way, blocks_per_s_each_way):
        frame_s = can_fd_frame_time_s(arbitration_bps, data_bps, fd_length(size)) if fd else \
            can_classic_frame_bits(size) / arbitration_bps
        needed_s += rate * frame_s
    name = (f"CAN FD at {arbitration_bps / 1e6:g}/{data_bps / 1e6:g} Mbit/s" if fd
            else f"classic CAN at {arbitration_bps / 1e6:g} Mbit/s")
    return Budget(name, needed_s, 1.0, "s of bus time per s")


def serial_budget(payload_bytes_each_way, messages_per_s_each_way, baud):
    """Bytes/s one direction of a full-duplex line needs (the busier one) against what the line carries."""
    for size in payload_bytes_each_way:
        if size > MAVLINK2_MAX_PAYLOAD:
            raise BudgetError(f"a {size}-byte payload exceeds MAVLink 2's {MAVLINK2_MAX_PAYLOAD} bytes")
    needed = max((size + MAVLINK2_FRAMING_BYTES) * rate
                 for size, rate in zip(payload_bytes_each_way, messages_per_s_each_way))
    return Budget(f"{baud} baud", needed, serial_bytes_per_s(baud), "B/s")


def fd_length(size):
    """The shortest CAN FD data length that holds ``size`` bytes (BudgetError beyond 64)."""
    for length in FD_LENGTHS:
        if size <= length:
            return length
    raise BudgetError(f"{size} bytes exceed a CAN FD frame")


def _human(value):
    for factor, prefix in ((1e6, "M"), (1e3, "k")):
        if abs(value) >= factor:
            return f"{value / factor:.3g}{prefix}"
    return f"{value:.3g}"
