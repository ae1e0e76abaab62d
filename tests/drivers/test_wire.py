"""Wire blocks against an independent bitwise CRC-32 and hand-packed bytes; sequence accounting; bus budgets."""

import struct

import numpy as np
import pytest

from drivers.budget import (BudgetError, can_budget, can_classic_frame_bits, can_fd_frame_time_s, check,
                            serial_budget, serial_bytes_per_s)
from drivers.sequence import DUPLICATE, GAP, IN_ORDER, LATE, BlockSequence
from drivers.wire import (BlockFormat, ChannelCoding, WireCrcError, WireFormatError, WireRangeError)

FORMAT = BlockFormat((ChannelCoding("voltage_2H_v", 0.05, 500.0), ChannelCoding("current_2H_a", 1e-5),
                      ChannelCoding("angle_rad", 2 * np.pi / 65536, np.pi)), samples=4)


def crc32_bitwise(data):
    """CRC-32 (IEEE 802.3, reflected, polynomial 0xEDB88320), one bit at a time."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0xEDB88320 if crc & 1 else 0)
    return crc ^ 0xFFFFFFFF


def values(rng):
    return np.column_stack([rng.uniform(0, 1000, 4), rng.uniform(-0.3, 0.3, 4), rng.uniform(0, 2 * np.pi, 4)])


def test_round_trip_within_half_a_count_and_the_bytes_are_as_documented():
    rng = np.random.default_rng(0)
    x = values(rng)
    data = FORMAT.encode(x, seq=65537, first_sample=2**32 + 7)
    assert len(data) == FORMAT.size_bytes == 8 + 4 * 3 * 2 + 4
    assert struct.unpack_from("<HBBI", data) == (1, 4, 3, 7)  # both counters wrap
    assert struct.unpack_from("<I", data, len(data) - 4)[0] == crc32_bitwise(data[:-4])
    counts = np.frombuffer(data[8:-4], dtype="<i2").reshape(4, 3)
    assert counts[0, 0] == round((x[0, 0] - 500.0) / 0.05)
    seq, first, decoded = FORMAT.decode(data)
    assert (seq, first) == (1, 7)
    assert np.all(np.abs(decoded - x) <= np.array([0.05, 1e-5, 2 * np.pi / 65536])[None, :] / 2 + 1e-12)


def test_int32_counts_without_crc():
    wide = BlockFormat((ChannelCoding("x_m", 1e-12),), samples=2, count_bytes=4, crc=False)
    data = wide.encode([[1e-3], [-2e-3]], 3, 9)
    assert len(data) == 8 + 8
    assert wide.decode(data)[2] == pytest.approx(np.array([[1e-3], [-2e-3]]), abs=1e-12)


@pytest.mark.parametrize("position", [0, 5, 12, 30])
def test_any_corrupted_byte_fails_the_crc(position):
    data = bytearray(FORMAT.encode(values(np.random.default_rng(1)), 5, 100))
    data[position] ^= 0x10
    with pytest.raises(WireCrcError):
        FORMAT.decode(bytes(data))


def test_bad_blocks_and_values_are_refused_naming_the_rule():
    x = values(np.random.default_rng(2))
    with pytest.raises(WireFormatError, match="a block is 36 bytes, got 35"):
        FORMAT.decode(FORMAT.encode(x, 0, 0)[:-1])
    lying = bytearray(FORMAT.encode(x, 0, 0)[:-4])
    lying[2] = 2  # a header that says 2 samples, with a valid CRC
    lying += struct.pack("<I", crc32_bitwise(bytes(lying)))
    with pytest.raises(WireFormatError, match="block says 2 samples x 3 channels, the format has 4 x 3"):
        FORMAT.decode(bytes(lying))
    x[2, 1] = 0.5  # 0.5 A at 1e-5 A per count: beyond int16
    with pytest.raises(WireRangeError, match=r"channel 'current_2H_a' sample 2: 0.5 outside \[-0.32768, 0.32767\]"):
        FORMAT.encode(x, 0, 0)
    x[2, 1] = np.nan
    with pytest.raises(WireRangeError, match="current_2H_a"):
        FORMAT.encode(x, 0, 0)
    with pytest.raises(WireFormatError, match="shape"):
        FORMAT.encode(x[:3], 0, 0)
    with pytest.raises(WireFormatError, match="samples per block"):
        BlockFormat(FORMAT.channels, samples=0)
    with pytest.raises(WireFormatError, match="scale must be finite and > 0"):
        BlockFormat((ChannelCoding("x", 0.0),), samples=1)


def test_sequence_counts_every_injected_fault_exactly():
    n = 10
    tracker = BlockSequence(n)
    sent = [(k, k * n) for k in range(1000)]
    stream = []
    for k, block in enumerate(sent):
        if k % 7 == 3:  # dropped
            continue
        stream.append(block)
        if k % 11 == 5:  # duplicated at once
            stream.append(block)
    stream[100], stream[101] = stream[101], stream[100]  # one pair reordered
    verdicts = [tracker.accept(*b)[0] for b in stream]
    dropped = sum(1 for k in range(1000) if k % 7 == 3)
    duplicated = sum(1 for k in range(1000) if k % 11 == 5 and k % 7 != 3)
    c = tracker.counters
    assert c.duplicates == duplicated == verdicts.count(DUPLICATE)
    assert c.late == 1 == verdicts.count(LATE)
    # the late block's samples count as lost: the time axis never waits for it
    assert c.samples_lost == (dropped + 1) * n
    assert verdicts.count(IN_ORDER) + verdicts.count(GAP) == 1000 - dropped - 1


def test_sequence_follows_the_32_bit_sample_index_across_its_wrap():
    tracker = BlockSequence(4)
    start = 2**32 - 8
    assert tracker.accept(65534, start) == (IN_ORDER, 0)
    assert tracker.accept(65535, start + 4) == (IN_ORDER, 0)
    assert tracker.accept(0, (start + 8) & 0xFFFFFFFF) == (IN_ORDER, 0)
    assert tracker.accept(2, (start + 16) & 0xFFFFFFFF) == (GAP, 4)
    assert tracker.accept(2, (start + 16) & 0xFFFFFFFF) == (DUPLICATE, 0)


def test_link_capacities_are_the_worked_out_numbers():
    assert 1e6 / can_classic_frame_bits(8) == pytest.approx(7407, abs=1)  # worst-case stuffing
    assert 1e6 / can_classic_frame_bits(8, worst_case=False) == pytest.approx(9009, abs=1)
    assert 5800 < 1 / can_fd_frame_time_s(1e6, 5e6, 64) < 1 / can_fd_frame_time_s(1e6, 5e6, 64, False) < 7200
    assert serial_bytes_per_s(921600) / 10_000 == pytest.approx(9.2, abs=0.05)  # bytes per 100 us tick


def test_the_budget_check_refuses_with_the_numbers():
    # 8 int16 channels at 10 kHz in messages of 10 samples: 8 + 160 bytes of payload each, 1000 messages/s
    with pytest.raises(BudgetError, match=r"needs 180k B/s, 921600 baud carries 92.2k B/s"):
        check(serial_budget([168, 36], [1000, 1000], 921600))
    assert check(serial_budget([168, 36], [250, 1000], 921600)).utilisation < 0.8  # at 2.5 kHz it fits
    twelve = BlockFormat(tuple(ChannelCoding(f"c{i}", 1.0) for i in range(12)), samples=2)
    commands = BlockFormat(tuple(ChannelCoding(f"u{i}", 0.05) for i in range(4)), samples=2)
    sizes = [twelve.size_bytes, commands.size_bytes]
    with pytest.raises(BudgetError, match=r"needs 1.38 s of bus time per s, CAN FD at 1/5 Mbit/s carries 1 s"):
        check(can_budget(sizes, [5000, 5000]))
    assert check(can_budget(sizes, [2500, 2500])).utilisation < 0.8
    with pytest.raises(BudgetError, match="does not fit one classic CAN frame"):
        can_budget(sizes, [10, 10], fd=False)
