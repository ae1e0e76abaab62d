"""The shared-memory segment a DAQ process writes samples into and the rig PC writes commands into.

One file, memory-mapped by both processes (under ``/dev/shm``: RAM, no disk),
laid out as ``drivers/rotorsense_shm.h`` declares it for a DAQ written in C
(docs/wire-formats.md, "Shared memory"). All fields are little-endian 64-bit
words, so both sides read them as ``int64``/``double`` arrays:

- a 512-byte header: magic, layout version, the SHA-256 of the link contract
  (:func:`contract_text`: rate, input and command channels in order), the
  geometry of the two rings, the DAQ's pid and state; on its own cache line
  the DAQ's publication counter and heartbeat, on another the rig PC's;
- the input ring (DAQ -> rig PC) and the command ring (rig PC -> DAQ), each
  of ``slots`` slots of :func:`slot_words` words: ``begin`` stamp, sample
  index, the writer's CLOCK_MONOTONIC time (ns), the values, ``end`` stamp.

The DAQ creates the file (it streams from power-on) and removes it when it
ends; the rig PC attaches, and refuses a segment of another layout version or
of another rig's contract. One rig PC at a time: it holds an exclusive
``flock`` on the file while attached. The stamps and their ordering rules are
:mod:`drivers.shm_ring`'s.

Python 3.11's ``multiprocessing.shared_memory`` is not used: its resource
tracker unlinks a segment when a process that only attached to it exits.
"""

import contextlib
import errno
import fcntl
import hashlib
import mmap
import os
import stat
import struct
from dataclasses import dataclass

import numpy as np
from numba import njit

from dsp.ordering import release_fence

LAYOUT_VERSION = 1
MAGIC = b"RSNSSHM1"
HEADER_BYTES = 512
WORD = 8
CACHE_LINE_WORDS = 8
MIN_RING_S = 0.1  # rings shorter than 100 ms are refused: a rig PC descheduled that long must not lose samples
DEFAULT_PATH = "/dev/shm/rotorsense"

# header words (int64 unless noted)
H_MAGIC, H_VERSION, H_HEADER_BYTES = 0, 1, 2
H_HASH = 3  # 4 words: the contract's SHA-256
H_RATE_HZ = 7  # float64
H_IN_CHANNELS, H_OUT_CHANNELS, H_IN_SLOTS, H_OUT_SLOTS, H_IN_OFFSET, H_OUT_OFFSET, H_IN_SLOT_WORDS, \
    H_OUT_SLOT_WORDS, H_TOTAL_BYTES, H_WRITER_PID, H_WRITER_STATE = range(8, 19)
# written by the DAQ only (their own cache line)
H_IN_PUBLISHED, H_WRITER_HEARTBEAT_NS = 32, 33
# written by the rig PC only (their own cache line)
H_OUT_PUBLISHED, H_READER_HEARTBEAT_NS, H_READER_PID, H_READER_STATE = 40, 41, 42, 43

WRITER_PREPARING, WRITER_STREAMING, WRITER_ENDED = 0, 1, 2
READER_NONE, READER_ATTACHED, READER_RUNNING, READER_LEFT = 0, 1, 2, 3

# slot words: begin stamp, sample index, writer's clock (ns), values..., end stamp (at SLOT_VALUES + channels)
SLOT_BEGIN, SLOT_INDEX, SLOT_STAMP_NS, SLOT_VALUES = 0, 1, 2, 3


class ShmLayoutError(ValueError):
    """The segment is missing, of another layout or rig, or cannot be made."""


class ShmNotReadyError(ShmLayoutError):
    """No segment yet, or one its DAQ is still making (shorter than a header, or its magic not yet written):
    a rig PC that starts first waits for it."""


def slot_words(channels):
    """Words of one slot carrying ``channels`` values, padded to whole 64-byte cache lines."""
    used = SLOT_VALUES + int(channels) + 1
    return -(-used // CACHE_LINE_WORDS) * CACHE_LINE_WORDS


def contract_text(layout, rate_hz):
    """What both sides must agree on, as text: the rate, the input slot's channels (the rig's link frame, in
    order) and the command slot's (one voltage per actuator). Its SHA-256 is the header's rig hash."""
    return (f"rotorsense shared memory v{LAYOUT_VERSION}\n"
            f"rate_hz {float(rate_hz):.9g}\n"
            f"input {','.join(layout.link_channels)}\n"
            f"command {','.join(layout.command_channels)}\n")


def contract_hash(layout, rate_hz):
    """The 32-byte SHA-256 of :func:`contract_text`."""
    return hashlib.sha256(contract_text(layout, rate_hz).encode()).digest()


@dataclass(frozen=True)
class Geometry:
    """Sizes of a segment: channels per input slot, per command slot, and the slots of each ring."""

    rate_hz: float
    in_channels: int
    out_channels: int
    in_slots: int
    out_slots: int

    def __post_init__(self):
        if not (np.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ShmLayoutError(f"rate_hz must be a finite rate > 0 Hz, got {self.rate_hz!r}")
        if self.in_channels < 1 or self.out_channels < 1:
            raise ShmLayoutError(f"a slot carries at least one value, got {self.in_channels} input and "
                                 f"{self.out_channels} command channels")
        least = int(np.ceil(MIN_RING_S * self.rate_hz))
        for name, slots in (("input", self.in_slots), ("command", self.out_slots)):
            if slots < max(least, 2):
                raise ShmLayoutError(f"the {name} ring must hold at least {MIN_RING_S * 1e3:g} ms of samples "
                                     f"({max(least, 2)} slots at {self.rate_hz:g} Hz), got {slots}")

    @property
    def in_slot_words(self):
        return slot_words(self.in_channels)

    @property
    def out_slot_words(self):
        return slot_words(self.out_channels)

    @property
    def in_offset(self):
        return HEADER_BYTES

    @property
    def out_offset(self):
        return self.in_offset + self.in_slots * self.in_slot_words * WORD

    @property
    def total_bytes(self):
        return self.out_offset + self.out_slots * self.out_slot_words * WORD


def geometry_for(layout, rate_hz, ring_seconds=4.0):
    """The geometry a DAQ of this rig makes: rings of ``ring_seconds`` (at least 100 ms; 4 s as rt-fake-daq, [loop].ring_seconds)."""
    slots = max(int(round(ring_seconds * rate_hz)), 2)
    return Geometry(float(rate_hz), len(layout.link_channels), layout.n_actuators, slots, slots)


class Segment:
    """A mapped segment: ``header`` (64,) int64 and each ring as (slots, words) int64 and float64 views of
    the same memory (``in_i64``/``in_f64``, ``out_i64``/``out_f64``). Made by :func:`create` (the DAQ) or
    :func:`attach` (the rig PC); :meth:`close` unmaps (and, for the creator, marks it ended and removes it)."""

    def __init__(self, path, fd, memory, geometry, owner):
        self.path = path
        self._fd = fd
        self._memory = memory
        self.geometry = geometry
        self.owner = owner
        self.header = np.frombuffer(memory, dtype=np.int64, count=HEADER_BYTES // WORD)
        g = geometry
        self.in_i64 = np.frombuffer(memory, dtype=np.int64, count=g.in_slots * g.in_slot_words,
                                    offset=g.in_offset).reshape(g.in_slots, g.in_slot_words)
        self.in_f64 = self.in_i64.view(np.float64)
        self.out_i64 = np.frombuffer(memory, dtype=np.int64, count=g.out_slots * g.out_slot_words,
                                     offset=g.out_offset).reshape(g.out_slots, g.out_slot_words)
        self.out_f64 = self.out_i64.view(np.float64)
        self._inode = os.fstat(fd).st_ino

    def rings(self):
        """(header, in_i64, in_f64, out_i64, out_f64) for the compiled readers and writers."""
        return self.header, self.in_i64, self.in_f64, self.out_i64, self.out_f64

    @property
    def closed(self):
        return self._memory is None

    def close(self):
        """Unmap; the creator (the DAQ) first marks the segment ended and removes its file if it is still its own."""
        if self._memory is None:
            return
        if self.owner:
            self.header[H_WRITER_STATE] = WRITER_ENDED
            try:
                if os.stat(self.path).st_ino == self._inode:
                    os.unlink(self.path)
            except FileNotFoundError:
                pass
        # the numpy views keep the buffer exported: drop them before closing the map
        self.header = self.in_i64 = self.in_f64 = self.out_i64 = self.out_f64 = None
        memory, self._memory = self._memory, None
        try:
            memory.close()
        except BufferError:  # a view still held elsewhere: the map goes when that view goes
            pass
        os.close(self._fd)


def pid_alive(pid):
    """Whether a process ``pid`` (> 0) exists (one of another user counts: the kill probe is refused)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _read_header(path):
    """The header words of an existing file, or None if it is too short to hold one."""
    with open(path, "rb") as handle:
        data = handle.read(HEADER_BYTES)
    if len(data) < HEADER_BYTES:
        return None
    return np.frombuffer(data, dtype=np.int64)


def check_replaceable(path):
    """ShmLayoutError unless ``path`` is free for a new segment: nothing there (returns None), or a segment
    whose DAQ ended or died (returns its ``os.stat_result``: :func:`create` replaces that very file). A live
    DAQ's segment and any other file are refused (never removed). Cheap: a DAQ checks it before its compile,
    and :func:`create` again when it makes the segment."""
    path = os.fspath(path)
    try:
        found = os.lstat(path)
    except FileNotFoundError:
        return None
    if not stat.S_ISREG(found.st_mode):
        raise ShmLayoutError(f"{path}: exists and is not a regular file: choose another path")
    words = _read_header(path)
    if words is None or words[H_MAGIC] != _magic_word():
        raise ShmLayoutError(f"{path}: exists and is not a rotorsense segment: remove it yourself or choose "
                             "another path")
    if words[H_WRITER_STATE] != WRITER_ENDED and pid_alive(int(words[H_WRITER_PID])):
        raise ShmLayoutError(f"{path}: another DAQ (pid {int(words[H_WRITER_PID])}) is writing this segment")
    return found


def check_room(path, geometry, reclaimed_bytes=0):
    """ShmLayoutError unless the folder of ``path`` exists and has room for a segment of ``geometry``, counting
    ``reclaimed_bytes`` of a dead segment that the new one replaces (checked before any page is taken: a full
    tmpfs starves everything on it); returns the folder."""
    path = os.fspath(path)
    directory = os.path.dirname(path) or "."
    if not os.path.isdir(directory):
        raise ShmLayoutError(f"{path}: no folder {directory} (on Linux, /dev/shm is the RAM-backed one)")
    free = _free_bytes(directory) + reclaimed_bytes
    if geometry.total_bytes > free:
        raise ShmLayoutError(_no_room(path, geometry, directory, free))
    return directory


def create(path, layout, geometry):
    """The DAQ's side: a new segment at ``path`` for ``layout`` (hil.layout.RigLayout) with ``geometry``,
    state preparing. A segment left by a DAQ that ended or died is replaced; one whose DAQ still streams, and
    any file that is not a rotorsense segment, are refused (ShmLayoutError), never removed.

    The segment is made whole under a name of this process's (``PATH.making-PID``) and then linked to
    ``path`` (``link`` fails if a file appeared there meanwhile): a rig PC never finds a half-made segment,
    and a DAQ killed while making one leaves only that name, which the next DAQ removes."""
    path = os.fspath(path)
    old = check_replaceable(path)
    directory = check_room(path, geometry, old.st_size if old is not None else 0)
    _remove_abandoned(path)
    making = f"{path}.making-{os.getpid()}"
    fd = os.open(making, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o660)
    try:
        os.fchmod(fd, 0o660)  # whatever the umask: a rig PC of the DAQ's group may run as another user
        # allocated now, not sparse: a tmpfs that fills up later would kill either process with SIGBUS mid-run
        os.posix_fallocate(fd, 0, geometry.total_bytes)
        memory = mmap.mmap(fd, geometry.total_bytes, mmap.MAP_SHARED, mmap.PROT_READ | mmap.PROT_WRITE)
    except OSError as error:
        os.close(fd)
        os.unlink(making)
        if error.errno == errno.ENOSPC:  # taken by another process since the check
            raise ShmLayoutError(_no_room(path, geometry, directory, _free_bytes(directory))) from None
        raise
    segment = Segment(path, fd, memory, geometry, owner=True)
    h = segment.header
    h[H_VERSION] = LAYOUT_VERSION
    h[H_HEADER_BYTES] = HEADER_BYTES
    h[H_HASH:H_HASH + 4] = np.frombuffer(contract_hash(layout, geometry.rate_hz), dtype=np.int64)
    h[H_RATE_HZ:H_RATE_HZ + 1].view(np.float64)[0] = geometry.rate_hz
    h[H_IN_CHANNELS], h[H_OUT_CHANNELS] = geometry.in_channels, geometry.out_channels
    h[H_IN_SLOTS], h[H_OUT_SLOTS] = geometry.in_slots, geometry.out_slots
    h[H_IN_OFFSET], h[H_OUT_OFFSET] = geometry.in_offset, geometry.out_offset
    h[H_IN_SLOT_WORDS], h[H_OUT_SLOT_WORDS] = geometry.in_slot_words, geometry.out_slot_words
    h[H_TOTAL_BYTES] = geometry.total_bytes
    h[H_WRITER_PID] = os.getpid()
    h[H_WRITER_STATE] = WRITER_PREPARING
    store_released(h, H_MAGIC, _magic_word())  # last: a reader that sees the magic sees a whole header
    try:
        if old is not None:
            with contextlib.suppress(FileNotFoundError):  # the dead segment checked above, not one since
                if os.lstat(path).st_ino == old.st_ino:
                    os.unlink(path)
        os.link(making, path)
    except FileExistsError:
        segment.owner = False  # not ours to end or remove
        segment.close()
        raise ShmLayoutError(f"{path}: another DAQ made a segment there while this one made its own") from None
    finally:
        os.unlink(making)
    return segment


def _remove_abandoned(path):
    """Remove the ``PATH.making-PID`` files of DAQs that died while making a segment."""
    directory = os.path.dirname(path) or "."
    prefix = os.path.basename(path) + ".making-"
    for name in os.listdir(directory):
        if name.startswith(prefix) and name[len(prefix):].isdigit() and not pid_alive(int(name[len(prefix):])):
            with contextlib.suppress(FileNotFoundError):  # another DAQ removed it first
                os.unlink(os.path.join(directory, name))


def _free_bytes(directory):
    found = os.statvfs(directory)
    return found.f_bavail * found.f_frsize


def _no_room(path, geometry, directory, free):
    return (f"{path}: no room for a segment of {geometry.total_bytes / 2**20:.1f} MiB in {directory} "
            f"({free / 2**20:.1f} MiB free): shorter rings, or a larger tmpfs")


@njit(cache=True, nogil=True)
def store_released(words, index, value):
    """``words[index] = value`` after a release fence: the stores before it are visible first (AArch64)."""
    release_fence()
    words[index] = value


def _magic_word():
    return struct.unpack("<q", MAGIC)[0]


def attach(path, layout, rate_hz):
    """The rig PC's side: map the segment at ``path`` and check it is this rig's (ShmLayoutError naming what
    differs otherwise); take the reader's lock (one rig PC at a time)."""
    path = os.fspath(path)
    try:
        fd = os.open(path, os.O_RDWR)
    except FileNotFoundError:
        raise ShmNotReadyError(f"{path}: no shared-memory segment (is the DAQ running? rt-fake-daq --link shm "
                               "makes one)") from None
    try:
        size = os.fstat(fd).st_size
        if size < HEADER_BYTES:
            raise ShmNotReadyError(f"{path}: {size} bytes, not a rotorsense segment (its header alone is "
                                   f"{HEADER_BYTES}; a DAQ still making it, or another file)")
        words = np.frombuffer(os.pread(fd, HEADER_BYTES, 0), dtype=np.int64)
        if words[H_MAGIC] == 0:
            raise ShmNotReadyError(f"{path}: no magic yet (a DAQ still making it, or another file)")
        if words[H_MAGIC] != _magic_word():
            raise ShmLayoutError(f"{path}: not a rotorsense segment (magic {words[:1].tobytes()!r}, expected "
                                 f"{MAGIC!r})")
        if words[H_VERSION] != LAYOUT_VERSION:
            raise ShmLayoutError(f"{path}: layout version {int(words[H_VERSION])}, this rotorsense reads version "
                                 f"{LAYOUT_VERSION}")
        expected = contract_hash(layout, rate_hz)
        found = words[H_HASH:H_HASH + 4].tobytes()
        if found != expected:
            rate = float(words[H_RATE_HZ:H_RATE_HZ + 1].view(np.float64)[0])
            raise ShmLayoutError(
                f"{path}: the DAQ writes for another rig: its contract hash {found.hex()[:16]}..., this rig's "
                f"{expected.hex()[:16]}... (the DAQ's rate {rate:g} Hz, {int(words[H_IN_CHANNELS])} input and "
                f"{int(words[H_OUT_CHANNELS])} command channels; this rig: {rate_hz:g} Hz, "
                f"{len(layout.link_channels)} and {layout.n_actuators}; rt-layout prints the contract)")
        writer = int(words[H_WRITER_PID])
        if words[H_WRITER_STATE] == WRITER_ENDED:
            raise ShmLayoutError(f"{path}: the DAQ that wrote this segment (pid {writer}) has ended its stream")
        if not pid_alive(writer):
            raise ShmLayoutError(f"{path}: the DAQ that wrote this segment (pid {writer}) is gone; the segment is "
                                 "stale (a new DAQ replaces it)")
        geometry = Geometry(float(words[H_RATE_HZ:H_RATE_HZ + 1].view(np.float64)[0]), int(words[H_IN_CHANNELS]),
                            int(words[H_OUT_CHANNELS]), int(words[H_IN_SLOTS]), int(words[H_OUT_SLOTS]))
        for word, value, name in ((H_HEADER_BYTES, HEADER_BYTES, "header size"),
                                  (H_IN_OFFSET, geometry.in_offset, "input ring offset"),
                                  (H_OUT_OFFSET, geometry.out_offset, "command ring offset"),
                                  (H_IN_SLOT_WORDS, geometry.in_slot_words, "input slot words"),
                                  (H_OUT_SLOT_WORDS, geometry.out_slot_words, "command slot words"),
                                  (H_TOTAL_BYTES, size, "total size (the file's)")):
            if words[word] != value:
                raise ShmLayoutError(f"{path}: header says {name} {int(words[word])}, the layout gives {value}")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ShmLayoutError(f"{path}: another rig PC (pid {int(words[H_READER_PID])}) reads this segment: one "
                                 "reader at a time") from None
        memory = mmap.mmap(fd, size, mmap.MAP_SHARED, mmap.PROT_READ | mmap.PROT_WRITE)
    except BaseException:
        os.close(fd)
        raise
    return Segment(path, fd, memory, geometry, owner=False)
