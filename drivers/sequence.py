"""Receiver-side accounting of sample blocks: in order, a gap (samples lost), a duplicate, or late (reordered).

The DAQ's sample index of each block's first sample is the time axis: a gap
is counted in samples (the loop marks them and never shifts the time axis),
and a block that arrives after a later one was taken is dropped, its
samples staying counted as lost. Duplicates (the same sequence number and
index seen recently) are dropped and counted apart from late blocks.
"""

from collections import deque
from dataclasses import dataclass

IN_ORDER, GAP, DUPLICATE, LATE = "in_order", "gap", "duplicate", "late"


def _signed32(value):
    value &= 0xFFFFFFFF
    return value - (1 << 32) if value >= (1 << 31) else value


@dataclass
class SequenceCounters:
    blocks_in_order: int = 0
    gaps: int = 0
    samples_lost: int = 0
    duplicates: int = 0
    late: int = 0

    def as_dict(self):
        return dict(self.__dict__)


class BlockSequence:
    """``accept(seq, first_sample[, samples])`` -> (verdict, samples lost just before this block).

    ``samples``: this block's length, where blocks are not all ``samples_per_block`` long (a replay).
    """

    def __init__(self, samples_per_block, history=256):
        if samples_per_block < 1:
            raise ValueError(f"samples_per_block must be >= 1, got {samples_per_block}")
        self.samples_per_block = int(samples_per_block)
        self.counters = SequenceCounters()
        self.next_sample = None  # unwrapped index of the sample expected next
        self._recent = deque(maxlen=int(history))
        self._recent_set = set()

    def accept(self, seq, first_sample, samples=None):
        key = (seq & 0xFFFF, first_sample & 0xFFFFFFFF)
        if self.next_sample is None:
            self.next_sample = first_sample & 0xFFFFFFFF
        ahead = _signed32(first_sample - self.next_sample)
        if ahead < 0:
            if key in self._recent_set:
                self.counters.duplicates += 1
                return DUPLICATE, 0
            self.counters.late += 1
            return LATE, 0
        self._remember(key)
        self.next_sample += ahead + (self.samples_per_block if samples is None else samples)
        if ahead == 0:
            self.counters.blocks_in_order += 1
            return IN_ORDER, 0
        self.counters.gaps += 1
        self.counters.samples_lost += ahead
        return GAP, ahead

    def _remember(self, key):
        if len(self._recent) == self._recent.maxlen:
            self._recent_set.discard(self._recent[0])
        self._recent.append(key)
        self._recent_set.add(key)
