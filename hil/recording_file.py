"""rt-loop recordings on disk: the one writer and the one reader, crash-safe and exclusive.

``rt-loop --record run.h5`` gives two things side by side::

    run.h5          the index, an ordinary HDF5 file: attrs format, config (JSON), versions (JSON),
                    rate_hz, created_utc, rows_lost, saturated, complete, summary (JSON),
                    selfsense_taps (the self-sensing filter the virtual displacement went through),
                    rig_description (JSON: the model and plant specs' TOML text); /ticks a virtual dataset
                    over the parts (columns and units in its attrs; grouped: below); /gaps (k, 2) int64
                    [first tick index, rows lost] for every stretch the recorder lost
    run.h5.parts/   the data: part-000000.h5, part-000001.h5, ... each /ticks (rows, columns), one column
                    per chunk, every chunk deflate-compressed and Fletcher-32 checksummed, at most one
                    flush interval of ticks;
                    group-L-NNNNNN.h5, virtual datasets over 64 parts (L = 1) or 64 groups of level L - 1,
                    written once, so the index maps fewer than 64 entries per level however long the run

Every part and every new index is written under a temporary name, fsynced and
renamed into place (a rename is atomic), so whatever ends the process,
SIGKILL or a power loss included, ``run.h5`` is a closed, consistent HDF5 file
that plain h5py and any HDF5 tool open, holding every part flushed before:
all but the last flush interval (1 s) of ticks. ``complete`` is true only
after a clean end (the summary stored); a recording without it was cut short,
and :func:`open_recording` says so. Move both together (``mv run.h5 run.h5.parts DEST/``);
rename with hil.recording_move (``rt-recording mv``), since the index names its folder.

A writer holds an exclusive ``flock`` on ``run.h5.parts/.lock`` for its whole
life (the lock dies with the process; the file itself means nothing, so a
killed writer leaves no stale lock), so a second writer to the
same path is refused before it starts; an existing recording is replaced only
when the writer is told to (``overwrite``).

**Compact or full precision.** A compact recording (the default) stores
every column as int32 counts, ``value = offset + scale * count`` (the
/ticks attrs ``scale`` and ``offset``, one per column, also in every part),
the scales from the rig description's ADC model (hil.layout.RigLayout.
recording_codings); three counts are reserved: ``COUNT_NAN``, ``COUNT_POS_INF``
and ``COUNT_NEG_INF``, so a non-finite sample stays what it was; a finite
value beyond the int32 range is stored at the nearest limit and counted in
the index's ``saturated`` (per column). A full-precision one stores float64
values (``coding`` = "float64"). Either way the chunks go through HDF5's
shuffle and deflate filters: both are built into every HDF5 library, so
h5py, h5dump, HDFView and MATLAB read the data without a plugin (Blosc or
Zstandard would need one in every reader, for a few percent less).

Recordings made before this format (format 2, float64 without codings, and
format 1, one HDF5 file with /ticks and /gaps) still read; one that a killed older rt-loop left flagged open is named as
such, with the h5clear command that frees it.
"""

import contextlib
import errno
import fcntl
import io
import json
import os
import sys
from pathlib import Path

import numpy as np

from hil.outputs import OutputError, check_output_path

FORMAT = "rotorsense-recording-3"
READABLE_FORMATS = ("rotorsense-recording-1", "rotorsense-recording-2", FORMAT)
PARTS_SUFFIX = ".parts"
CHUNK_ROWS = 16384  # 1.6 s at 10 kHz: smaller and faster to read than 4096 rows (BENCHMARKS.md, "Recording")
LOCK_NAME = ".lock"
# Disk space held for the last index: a writer whose disk fills releases it and writes an index that says
# why the recording stopped early (a full disk), instead of leaving one a reader takes for a killed run.
RESERVE_NAME = ".reserve"
RESERVE_BYTES = 1 << 20
GROUP_SIZE = 64  # entries per group file of the index's hierarchy
SMALL_PART_ROWS = 2048  # a part of at most this many rows is read whole, not a column at a time
DEFLATE_LEVEL = 1  # zlib's level: 4 saves 10 % more, read 1.5x slower (tools/bench_recording.py --storage)
COUNT_NAN = -(2 ** 31)  # the reserved int32 counts of a compact recording
COUNT_POS_INF = 2 ** 31 - 1
COUNT_NEG_INF = -(2 ** 31) + 1
COUNT_LOWEST, COUNT_HIGHEST = COUNT_NEG_INF + 1, COUNT_POS_INF - 1  # the finite counts


def encode_counts(rows, scales, offsets):
    """(counts (n, columns) int32, saturated (columns,) int64) of float64 ``rows`` at ``scales``/``offsets``
    (columns,): the nearest count, non-finite values as the reserved counts, finite values beyond the
    int32 range at the nearest finite count (and counted)."""
    with np.errstate(over="ignore", invalid="ignore"):
        exact = (rows - offsets) / scales
    counts = np.rint(np.nan_to_num(exact, nan=0.0, posinf=COUNT_HIGHEST + 1.0, neginf=COUNT_LOWEST - 1.0))
    finite = np.isfinite(rows)
    beyond = finite & ((counts > COUNT_HIGHEST) | (counts < COUNT_LOWEST))
    counts = np.clip(counts, COUNT_LOWEST, COUNT_HIGHEST).astype(np.int32)
    counts[np.isnan(rows)] = COUNT_NAN
    counts[rows == np.inf] = COUNT_POS_INF
    counts[rows == -np.inf] = COUNT_NEG_INF
    return counts, beyond.sum(axis=0).astype(np.int64)


def decode_counts(counts, scales, offsets, out=None):
    """float64 values of int32 ``counts`` (n, columns), or (n,) of one column with scalar ``scales`` and
    ``offsets`` (:func:`encode_counts`' inverse, to the resolution); into ``out`` if given."""
    values = np.multiply(counts, scales, dtype=np.float64, out=out)
    values += offsets
    if counts.size and (counts.min() <= COUNT_NEG_INF or counts.max() == COUNT_POS_INF):  # rare: find them
        values[counts == COUNT_NAN] = np.nan
        values[counts == COUNT_POS_INF] = np.inf
        values[counts == COUNT_NEG_INF] = -np.inf
    return values


DIGEST_ATTR = "index_sha256"


def _canonical(value):
    """Bytes of an HDF5 attribute or dataset value that do not depend on how h5py hands it back (a list of
    str written comes back an object array; a Python int a numpy int64)."""
    array = np.asarray(value)
    if array.dtype.kind in "OUS":
        items = [x.decode() if isinstance(x, bytes) else str(x) for x in array.ravel()]
        return b"s" + repr(array.shape).encode() + "\x1f".join(items).encode()
    return array.dtype.str.encode() + repr(array.shape).encode() + np.ascontiguousarray(array).tobytes()


def index_digest(handle):
    """SHA-256 (hex) of an index's contents as a reader sees them: every root attribute but the digest, /ticks'
    attributes and shape, /gaps and /part_rows. Stored as the index's ``index_sha256``: a flipped byte anywhere
    in them (the rig description, the config, the codings) reads as a damaged index, never as other data."""
    import hashlib

    digest = hashlib.sha256()
    for where, attrs in (("/", handle.attrs), ("/ticks", handle["ticks"].attrs)):
        for key in sorted(k for k in attrs.keys() if k != DIGEST_ATTR):
            digest.update(f"{where}:{key}=".encode() + _canonical(attrs[key]) + b";")
    digest.update(repr(handle["ticks"].shape).encode())
    for name in ("gaps", "part_rows", "part_names"):
        if name in handle:
            digest.update(name.encode() + _canonical(handle[name][...]))
    return digest.hexdigest()


class RecordingError(ValueError):
    """A recording that cannot be written or read as asked; the message names the file and the reason."""


def _generation(name):
    """The generation a part or group file's name belongs to: ``part-000001.h5`` 0, ``part-g3-000001.h5`` 3."""
    rest = name.split("-", 1)[1] if "-" in name else ""
    head = rest.split("-", 1)[0]
    return int(head[1:]) if head.startswith("g") and head[1:].isdigit() else 0


def recording_exists(path):
    """True if a recording (its index, or any part or group file) is at ``path``; a parts folder holding only
    the lock file or temporary files is none."""
    path = Path(path)
    folder = parts_folder(path)
    if path.exists():
        return True
    return folder.is_dir() and any(p.name not in (LOCK_NAME, RESERVE_NAME) and not p.name.endswith(".tmp")
                                   for p in folder.iterdir())


def being_recorded(path):
    """True while a writer (this process or another) holds the recording's lock: a check a command makes before
    its preparation, so a second writer is refused at once (the writer itself refuses it again, atomically)."""
    lock = parts_folder(path) / LOCK_NAME
    try:  # for writing where allowed: NFS emulates flock with fcntl locks, and an exclusive one needs it
        handle = os.open(lock, os.O_RDWR)
    except OSError:
        try:
            handle = os.open(lock, os.O_RDONLY)
        except OSError:
            return False  # no lock file: nobody has ever held it
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as error:
        return error.errno in (errno.EWOULDBLOCK, errno.EAGAIN)
    else:
        fcntl.flock(handle, fcntl.LOCK_UN)
        return False
    finally:
        os.close(handle)


def parts_folder(path):
    """The folder of a recording's parts: ``run.h5`` -> ``run.h5.parts``."""
    path = Path(path)
    return path.with_name(path.name + PARTS_SUFFIX)


def _fsync_path(path, directory=False):
    fd = os.open(path, os.O_RDONLY | (os.O_DIRECTORY if directory else 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class RecordingWriter:
    """Writes one recording (module docstring): :meth:`append` rows, :meth:`flush` at least every second,
    :meth:`finish` once.

    ``columns``/``units``: one name and unit per column; ``attrs``: the index's attributes (values
    stored as given: strings, numbers); ``codings``: (scales, offsets), each (columns,), for a compact
    recording (int32 counts; an offset NaN: the column's first recorded value), None for full precision
    (float64). Raises :class:`RecordingError` before anything is written
    when the folder is missing, the path is being recorded by another process, or a recording is
    there and ``overwrite`` is false.
    """

    def __init__(self, path, columns, units, attrs, overwrite=False, codings=None):
        self.path = Path(path)
        self.parts = parts_folder(self.path)
        self.columns = [str(c) for c in columns]
        self.units = [str(u) for u in units]
        self.attrs = dict(attrs)
        self.width = len(self.columns)
        self.codings = None
        if codings is not None:
            scales, offsets = (np.asarray(c, dtype=np.float64) for c in codings)
            if scales.shape != (self.width,) or offsets.shape != (self.width,):
                raise ValueError(f"codings must be two arrays of {self.width} (one per column), got "
                                 f"{scales.shape} and {offsets.shape}")
            if not (np.all(np.isfinite(scales)) and np.all(scales > 0) and not np.any(np.isinf(offsets))):
                raise ValueError("codings: every scale must be finite and > 0, every offset finite (or NaN: the "
                                 "column's first recorded value)")
            self.codings = (scales, offsets)
        self.dtype = "f8" if self.codings is None else "i4"
        self.saturated = np.zeros(self.width, dtype=np.int64)
        try:
            check_output_path(self.path, "--record")
        except OutputError as error:
            raise RecordingError(str(error)) from None
        made_folder = not self.parts.exists()
        try:
            self.parts.mkdir(exist_ok=True)
            # the flock's target: a plain file opened for writing (NFS emulates flock with byte-range locks,
            # which need one); its existence means nothing, only the lock on it does
            self._lock = os.open(self.parts / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as error:
            if made_folder:
                with contextlib.suppress(OSError):  # not empty after all: not ours to clean
                    self.parts.rmdir()
            raise RecordingError(f"--record {self.path}: cannot make {self.parts}: {error.strerror}") from None
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            os.close(self._lock)
            if error.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise RecordingError(f"--record {self.path}: another process is recording to it") from None
            raise RecordingError(f"--record {self.path}: cannot lock {self.parts}: {error.strerror}") from None
        self.closed = False
        existed = recording_exists(self.path)  # with the lock held: no writer is making one now
        try:
            if existed and not overwrite:
                raise RecordingError(f"--record {self.path}: a recording is there already (--overwrite replaces it)")
            # Replacing a recording, it stays whole until this one has its first part: new files take names of
            # a generation the old one does not use, and the old files go only once the new index is in place.
            # Otherwise what is in the folder (the leftovers of an unfinished one: the lock is ours) goes now.
            # (an old recording of no part files, format 1's single file or an index of no rows, is kept alike)
            self.keeping_old = existed
            self.replacing = [old for old in self.parts.iterdir() if old.is_file() and (
                old.name.startswith(("part-", "group-")) or old.name.endswith(".tmp"))]
            generation = 0
            if existed:
                generation = 1 + max((_generation(old.name) for old in self.replacing), default=0)
            else:
                for old in self.replacing:
                    old.unlink()
                self.replacing = []
            self._infix = f"g{generation}-" if generation else ""
            self.part_rows = []
            self.part_names = []
            self.levels = [[]]  # per level, the (file name, rows) not grouped yet: parts, then group files
            self.groups_written = {}
            self.gaps = []
            self.pending = []
            self.rows_appended = 0
            self.rows_written = 0
            self.rows_lost = 0
            self.data_bytes = 0  # of the parts and group files written
            self.index_bytes = 0
            self.stopped_early = ""  # why the writer failed (fail()), stored in the last index
            self._reserve()
            if not existed:
                self._write_index(complete=False, summary=None)  # readable from the start
        except BaseException as error:
            self.closed = True
            if not existed:  # an index this writer renamed into place before failing goes too
                self.path.unlink(missing_ok=True)
            self._release(remove_folder=made_folder)
            if isinstance(error, OSError) and error.errno == errno.ENOSPC:
                raise RecordingError(f"--record {self.path}: the disk is full (no room for its index and the "
                                     f"{RESERVE_BYTES >> 20} MiB held for its last one)") from None
            if isinstance(error, OSError):
                raise RecordingError(f"--record {self.path}: cannot write there: {error}") from None
            raise

    def _reserve(self):
        """Allocate :data:`RESERVE_BYTES` on the disk for the last index (OSError ENOSPC when there is no room)."""
        fd = os.open(self.parts / RESERVE_NAME, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            os.posix_fallocate(fd, 0, RESERVE_BYTES)
        except OSError:
            os.close(fd)
            (self.parts / RESERVE_NAME).unlink(missing_ok=True)
            raise
        os.close(fd)

    def fail(self, error):
        """The recording cannot go on (``error``, an exception: a full disk, a failing one): release the disk space
        held for it, write a last index saying why (``stopped_early``; best effort) and release the lock."""
        if self.closed:
            return
        self.pending = []
        full = isinstance(error, OSError) and error.errno == errno.ENOSPC
        self.stopped_early = ("the disk filled (No space left on device)" if full else
                              f"{type(error).__name__}: {error}")
        (self.parts / RESERVE_NAME).unlink(missing_ok=True)
        if self.keeping_old:  # the old recording is still the one at the path: it stays whole, ours go
            self._remove_own_files()
        else:
            with contextlib.suppress(Exception):  # the disk may refuse even this; the last index flushed stays
                self._write_index(complete=False, summary=None)
        self.abandon()

    def _remove_own_files(self):
        """The part and group files this writer wrote (while the recording it replaces still stands)."""
        for name in self.part_names + [n for level in self.levels for n, _ in level if n.startswith("group-")]:
            (self.parts / name).unlink(missing_ok=True)

    def _release(self, remove_folder=False):
        (self.parts / RESERVE_NAME).unlink(missing_ok=True)
        fcntl.flock(self._lock, fcntl.LOCK_UN)
        os.close(self._lock)
        if remove_folder:
            (self.parts / LOCK_NAME).unlink(missing_ok=True)
            try:
                self.parts.rmdir()
            except OSError:
                return  # not empty after all: someone else's files stay

    def append(self, rows):
        """Queue rows (n, columns) for the next :meth:`flush`."""
        rows = np.asarray(rows, dtype=np.float64)
        if rows.ndim != 2 or rows.shape[1] != self.width:
            raise ValueError(f"rows must be (n, {self.width}), got {rows.shape}")
        if rows.shape[0]:
            self.pending.append(rows.copy())
            self.rows_appended += rows.shape[0]

    def add_gap(self, first_tick, lost):
        """Mark ``lost`` rows from tick ``first_tick`` on as lost (they are not in the file)."""
        self.gaps.append((int(first_tick), int(lost)))
        self.rows_lost += int(lost)

    def flush(self):
        """Write the queued rows as the next part, then the index that includes it (both durable on return)."""
        if self.closed:
            raise RecordingError(f"{self.path}: the writer is closed (finished, abandoned or failed)")
        if self.pending:
            rows = np.concatenate(self.pending)
            name = self.parts / f"part-{self._infix}{len(self.part_rows):06d}.h5"
            self.data_bytes += self._write_atomically(name, lambda f: self._part(f, rows))
            self.pending = []
            self.part_rows.append(rows.shape[0])
            self.part_names.append(name.name)
            self.levels[0].append((name.name, rows.shape[0]))
            self._group()
        if self.keeping_old and not self.part_rows:
            return  # nothing of the new recording yet: the old one stays as it is
        self._write_index(complete=False, summary=None)
        for old in self.replacing:  # the new index is in place: the recording it replaced goes
            old.unlink(missing_ok=True)
        self.replacing = []
        self.keeping_old = False

    def finish(self, summary=None):
        """Flush, write the final index, release the lock. ``summary`` (the run's, stored as JSON): given, the
        recording is marked ``complete``; None (a run that did not end cleanly), it is not."""
        if self.closed:
            return
        self.flush()
        if self.keeping_old and summary is None:  # an unclean end before any row: the old recording stays
            self._remove_own_files()
        else:  # a clean end replaces it, rows or not
            self._write_index(complete=summary is not None, summary=summary)
            for old in self.replacing:
                old.unlink(missing_ok=True)
            self.replacing = []
            self.keeping_old = False
        self.closed = True
        self._release()

    def abandon(self):
        """Release the lock without a final index (the recording stays as last flushed, marked incomplete)."""
        if not self.closed:
            self.closed = True
            self._release()

    def discard(self):
        """Remove the recording this writer made (index, parts, its folder) and release the lock: for a run
        that never started. Only files of this format go; anything else in the folder stays."""
        if self.closed:
            return
        self.closed = True
        if self.keeping_old:  # the recording it was to replace is still whole: only this writer's files go
            self._remove_own_files()
            self._release()
            return
        for old in self.parts.iterdir():
            if old.is_file() and (old.name.startswith(("part-", "group-")) or old.name.endswith(".tmp")):
                old.unlink()
        self.path.unlink(missing_ok=True)
        self._release(remove_folder=True)

    def _part(self, handle, rows):
        count = rows.shape[0]
        chunks = -(-count // CHUNK_ROWS)
        if self.codings is not None:
            self._resolve_offsets(rows)
            rows, saturated = encode_counts(rows, *self.codings)
            self.saturated += saturated
        # one column per chunk (a column compresses far better alone, and a reader of a few columns
        # decompresses only theirs); chunks of equal rows, at most CHUNK_ROWS: a part of 40 000 rows is
        # 3 x 13334, not 3 x 16384 with the last mostly padding (HDF5 stores every chunk whole)
        data = handle.create_dataset("ticks", data=rows, chunks=(-(-count // chunks), 1), shuffle=True,
                                     compression="gzip", compression_opts=DEFLATE_LEVEL, fletcher32=True)
        self._describe_coding(data)

    def _resolve_offsets(self, rows):
        """A NaN offset becomes the column's first finite value (0 if none), at the first part: a clock that
        starts anywhere (a DAQ's sample index: days of uptime) is stored relative to the recording's start."""
        scales, offsets = self.codings
        if np.isnan(offsets).any():
            offsets = offsets.copy()
            for column in np.flatnonzero(np.isnan(offsets)):
                finite = rows[np.isfinite(rows[:, column]), column]
                offsets[column] = finite[0] if finite.size else 0.0
            self.codings = (scales, offsets)

    def _describe_coding(self, data):
        data.attrs["coding"] = "float64" if self.codings is None else "int32 counts"
        if self.codings is not None:
            data.attrs["scale"], data.attrs["offset"] = self.codings
            data.attrs["count_nan"], data.attrs["count_pos_inf"], data.attrs["count_neg_inf"] = (
                COUNT_NAN, COUNT_POS_INF, COUNT_NEG_INF)

    def _write_atomically(self, final, write, temporary=None):
        """Build a file with ``write(handle)`` in memory, write it to ``temporary`` (default FINAL.tmp), fsync,
        rename it onto ``final``, fsync the folder; returns the file's size in bytes.

        HDF5 itself never writes to the disk: a full or failing disk is one OSError from ``os.write``
        here, with nothing half-open left inside the HDF5 library."""
        import h5py

        temporary = final.with_name(final.name + ".tmp") if temporary is None else temporary
        image = io.BytesIO()
        with h5py.File(image, "w") as handle:
            write(handle)
        view = image.getbuffer()
        data = memoryview(view)
        size = len(data)
        try:
            fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            try:
                while data:
                    data = data[os.write(fd, data):]
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(temporary, final)
        except BaseException:
            temporary.unlink(missing_ok=True)  # a file that did not make it leaves nothing behind
            raise
        finally:
            data.release()
            view.release()
        _fsync_path(final.parent if str(final.parent) else Path("."), directory=True)
        return size

    def _virtual_ticks(self, handle, entries, prefix=""):
        """/ticks of ``handle`` as a virtual dataset over ``entries`` [(file name, rows)] in order (their
        /ticks), named with ``prefix`` (a folder relative to ``handle``'s file); an empty dataset without any."""
        import h5py

        total = sum(rows for _, rows in entries)
        if not total:
            return handle.create_dataset("ticks", shape=(0, self.width), dtype=self.dtype)
        layout = h5py.VirtualLayout(shape=(total, self.width), dtype=self.dtype)
        start = 0
        for name, rows in entries:
            # HDF5 reads a virtual source's file name as a printf pattern: a literal % is written %%
            source = (prefix + name).replace("%", "%%")
            layout[start:start + rows] = h5py.VirtualSource(source, "ticks", shape=(rows, self.width))
            start += rows
        # a missing source reads as the fill value in other HDF5 tools: NaN, or the NaN count
        return handle.create_virtual_dataset("ticks", layout,
                                             fillvalue=np.nan if self.codings is None else COUNT_NAN)

    def _group(self):
        """Fold every GROUP_SIZE oldest entries of a level into one group file of the next (written once), so
        the index maps fewer than GROUP_SIZE entries per level: rewriting it each second costs the same after
        an hour as after a minute."""
        level = 0
        while level < len(self.levels):
            while len(self.levels[level]) >= GROUP_SIZE:
                members = self.levels[level][:GROUP_SIZE]
                number = self.groups_written.get(level, 0)
                name = f"group-{self._infix}{level + 1}-{number:06d}.h5"
                self.data_bytes += self._write_atomically(self.parts / name, lambda f: self._virtual_ticks(f, members))
                # only once the group file is in place do its members leave the level
                self.groups_written[level] = number + 1
                self.levels[level] = self.levels[level][GROUP_SIZE:]
                if level + 1 == len(self.levels):
                    self.levels.append([])
                self.levels[level + 1].append((name, sum(rows for _, rows in members)))
            level += 1

    def _write_index(self, complete, summary):
        import h5py

        total = sum(self.part_rows)
        entries = [entry for level in reversed(self.levels) for entry in level]  # the oldest (grouped) first

        def write(handle):
            ticks = self._virtual_ticks(handle, entries, prefix=f"{self.parts.name}/")
            ticks.attrs["columns"] = self.columns
            ticks.attrs["units"] = self.units
            self._describe_coding(ticks)
            handle.create_dataset("gaps", data=np.array(self.gaps, dtype=np.int64).reshape(-1, 2))
            handle.create_dataset("part_rows", data=np.array(self.part_rows, dtype=np.int64))
            handle.create_dataset("part_names", data=np.array(self.part_names, dtype=object),
                                  dtype=h5py.string_dtype())
            for key, value in self.attrs.items():
                handle.attrs[key] = value
            handle.attrs["format"] = FORMAT
            handle.attrs["rows_lost"] = self.rows_lost
            handle.attrs["saturated"] = self.saturated
            handle.attrs["complete"] = bool(complete)
            handle.attrs["summary"] = json.dumps(summary if summary is not None else {})
            if self.stopped_early:
                handle.attrs["stopped_early"] = self.stopped_early
            handle.attrs[DIGEST_ATTR] = index_digest(handle)  # last: over everything above

        self.index_bytes = self._write_atomically(self.path, write, temporary=self.parts / "index.h5.tmp")
        self.rows_written = total  # what a reader sees now

    @property
    def bytes_on_disk(self):
        """Bytes of the recording as it stands: the index, every part and group file."""
        return self.index_bytes + self.data_bytes

class Recording:
    """An rt-loop recording opened by :func:`open_recording`; :meth:`ticks` reads the rows.

    ``columns``, ``units`` (lists of str), ``rate_hz``, ``config`` (the stored config, a dict; None in a
    single-file recording that has none),
    ``summary`` (dict, empty if the run did not end cleanly), ``gaps`` (k, 2) int64, ``rows``,
    ``complete`` (False: the run was cut short, its last flush interval and summary missing),
    ``format`` ("rotorsense-recording-3", "-2" (float64 parts), "-1" (the single-file format)),
    ``coding`` ("int32 counts": compact, or "float64"), ``scales``/``offsets`` ((columns,) float64, or
    None for float64), ``saturated`` ((columns,) int64: values stored at the int32 limit),
    ``selfsense_taps`` (the self-sensing chain's filter as taps, hil.rig.chain_taps; None before format 3),
    ``rig_description`` ({"model_spec", "plant_spec"}: the specs' TOML text at recording time; None before).
    """

    def __init__(self, path):
        import h5py

        self.path = Path(path)
        if not self.path.exists():
            raise RecordingError(f"{self.path}: no such file")
        try:
            with h5py.File(self.path, "r") as handle:
                self._read_index(handle)
        except OSError as error:
            text = str(error)
            if "already open for write" in text:
                raise RecordingError(f"{self.path}: left flagged open by a killed writer (an rt-loop before "
                                     f"recording format 2); `h5clear -s {self.path}` frees it") from None
            if getattr(error, "errno", None) == errno.EAGAIN or "errno = 11" in text:
                raise RecordingError(f"{self.path}: another process has it open for writing (an rt-loop before "
                                     "recording format 2?)") from None
            raise RecordingError(f"{self.path}: not an rt-loop recording: not an HDF5 file, or damaged "
                                 f"({text})") from None
        except KeyError as error:
            raise RecordingError(f"{self.path}: a damaged or foreign index (missing {error})") from None

    def _read_index(self, handle):
        missing = [what for what, there in (("/ticks dataset", "ticks" in handle),
                                            ("rate_hz attribute", "rate_hz" in handle.attrs)) if not there]
        if missing:
            raise RecordingError(f"{self.path}: not an rt-loop recording (no {' and no '.join(missing)})")
        ticks = handle["ticks"]
        if "columns" not in ticks.attrs:
            raise RecordingError(f"{self.path}: not an rt-loop recording (its /ticks names no columns)")
        self.format = str(handle.attrs.get("format", "rotorsense-recording-1"))
        if self.format not in READABLE_FORMATS:
            raise RecordingError(f"{self.path}: written in {self.format!r}, which this rotorsense cannot read "
                                 f"(it reads {', '.join(READABLE_FORMATS)}): a newer build made it")
        if DIGEST_ATTR in handle.attrs:  # written by every writer since the digest came (older indexes have none)
            try:
                intact = str(handle.attrs[DIGEST_ATTR]) == index_digest(handle)
            except (OSError, KeyError, TypeError, ValueError):
                intact = False
            if not intact:
                raise RecordingError(f"{self.path}: a damaged index: its checksum ({DIGEST_ATTR}) does not match "
                                     "its contents, so the file changed after it was written; its parts folder may "
                                     "be intact, but this index cannot be trusted")
        self.columns = [c.decode() if isinstance(c, bytes) else str(c) for c in ticks.attrs["columns"]]
        self.units = [u.decode() if isinstance(u, bytes) else str(u) for u in ticks.attrs.get("units", [])]
        self.rate_hz = float(handle.attrs["rate_hz"])
        self.config = json.loads(handle.attrs["config"]) if "config" in handle.attrs else None
        self.summary = json.loads(handle.attrs.get("summary", "{}"))
        self.stopped_early = str(handle.attrs.get("stopped_early", ""))  # why its writer stopped, if it failed
        self.gaps = handle["gaps"][...].astype(np.int64).reshape(-1, 2) if "gaps" in handle else np.zeros((0, 2),
                                                                                                          np.int64)
        self.rows = int(ticks.shape[0])
        self.coding = str(ticks.attrs.get("coding", "float64"))
        self.scales = self.offsets = None
        if self.coding == "int32 counts":
            self.scales = np.asarray(ticks.attrs["scale"], dtype=np.float64)
            self.offsets = np.asarray(ticks.attrs["offset"], dtype=np.float64)
            if self.scales.shape != (len(self.columns),) or self.offsets.shape != (len(self.columns),):
                raise RecordingError(f"{self.path}: a damaged index (its scales and offsets do not match its "
                                     f"{len(self.columns)} columns)")
        elif self.coding != "float64":
            raise RecordingError(f"{self.path}: its /ticks coding {self.coding!r} is unknown to this rotorsense")
        self.saturated = np.asarray(handle.attrs.get("saturated", np.zeros(len(self.columns))), dtype=np.int64)
        described = handle.attrs.get("rig_description")
        try:
            self.rig_description = None if described is None else json.loads(described)
        except (TypeError, ValueError):
            raise RecordingError(f"{self.path}: a damaged index (its rig_description is not JSON)") from None
        taps = handle.attrs.get("selfsense_taps")
        self.selfsense_taps = None if taps is None else np.asarray(taps, dtype=np.float64)
        if self.format != "rotorsense-recording-1":
            self.complete = bool(handle.attrs["complete"])
            self.part_rows = [int(r) for r in handle["part_rows"][...]]
            names = handle["part_names"][...] if "part_names" in handle else None  # before: numbered from 0
            self.part_names = ([n.decode() if isinstance(n, bytes) else str(n) for n in names] if names is not None
                               else [f"part-{k:06d}.h5" for k in range(len(self.part_rows))])
        else:
            self.complete = bool(self.summary)
            self.part_rows = None

    def ticks(self, columns=None, order="C"):
        """The recorded rows (rows, columns) float64, every column or those named in ``columns`` (in that
        order); RecordingError naming the rows and loop time of a missing part or of a chunk whose checksum
        fails (never NaN or damaged rows in their place). ``order``: the array's memory layout, "C" (rows
        contiguous) or "F" (columns contiguous: faster to fill, and to read a column at a time)."""
        import h5py

        if isinstance(columns, str):
            raise TypeError("columns must be a list of names (column(name) reads one)")
        if order not in ("C", "F"):
            raise ValueError(f"order must be 'C' or 'F', got {order!r}")
        if columns is None:
            indices = list(range(len(self.columns)))
        else:
            unknown = [name for name in columns if name not in self.columns]
            if unknown:
                raise RecordingError(f"{self.path}: no column {unknown[0]!r} in this recording")
            indices = [self.columns.index(name) for name in columns]
        if self.part_rows is None:
            try:
                with h5py.File(self.path, "r") as handle:
                    ticks = handle["ticks"]
                    out = np.empty((ticks.shape[0], len(indices)), order=order)
                    self._read_chunks(ticks, 0, self.path.name, indices, out)
                    return out
            except OSError as error:
                raise RecordingError(f"{self.path}: cannot read its ticks ({error})") from None
        out = np.empty((self.rows, len(indices)), order=order)
        folder = parts_folder(self.path)
        start = 0
        for name, rows in zip(self.part_names, self.part_rows):
            part = folder / name
            where = self._where(start, start + rows)
            if not part.is_file():
                raise RecordingError(f"{self.path}: its part {part.name} ({where}) is missing from {folder}")
            try:
                with h5py.File(part, "r") as handle:
                    data = handle["ticks"]
                    if data.shape != (rows, len(self.columns)):
                        raise RecordingError(f"{self.path}: its part {part.name} ({where}) holds {data.shape} rows "
                                             f"x columns, the index says {(rows, len(self.columns))}")
                    if str(data.attrs.get("coding", "float64")) != self.coding or (
                            self.scales is not None and not (np.array_equal(data.attrs["scale"], self.scales)
                                                             and np.array_equal(data.attrs["offset"], self.offsets))):
                        raise RecordingError(f"{self.path}: its part {part.name} ({where}) is coded otherwise than "
                                             "the index says (a part of another recording?)")
                    self._read_chunks(data, start, part.name, indices, out[start:start + rows])
            except OSError as error:
                raise RecordingError(f"{self.path}: its part {part.name} ({where}) cannot be read ({error})") from None
            start += rows
        return out

    def column(self, name):
        """One column (rows,) by name (:meth:`ticks` reading only it)."""
        return self.ticks([name])[:, 0]

    def _time_of(self, row):
        """The loop time (s from the start, ticks / rate) of the ``row``-th recorded row, gaps counted."""
        return (row + lost_before(self.gaps, row)) / self.rate_hz

    def _where(self, first, stop):
        """Rows [first, stop) and the loop time they span (the end: the last row's tick plus one period)."""
        return (f"rows {first}-{stop - 1}, loop time {self._time_of(first):.3f}-"
                f"{self._time_of(stop - 1) + 1.0 / self.rate_hz:.3f} s")

    def _read_chunks(self, data, first_row, name, indices, out):
        """Columns ``indices`` of the dataset, decoded, into ``out`` (rows, len(indices)) float64: a column at a
        time where each chunk holds one column (format 3); a part of a few rows whole (one read costs less
        than one per column); otherwise (formats 1 and 2) one chunk of rows at a time, so memory stays a
        chunk's. After a failed read, chunk by chunk, so the error names the rows of the chunk whose checksum
        fails (``first_row``: the recording's row of the dataset's row 0)."""
        rows = data.shape[0]
        if data.chunks and data.chunks[1] == 1 and rows > SMALL_PART_ROWS:
            for position, column in enumerate(indices):  # a column named twice fills both places
                try:
                    values = data[:, column]  # contiguous, one column's chunks only
                except OSError:
                    self._locate_damage(data, first_row, name, [column])
                    raise
                target = out[:, position]
                if self.scales is None:
                    target[:] = values
                else:
                    decode_counts(values, self.scales[column], self.offsets[column], out=target)
            return
        step = rows if rows <= SMALL_PART_ROWS or not data.chunks else data.chunks[0]
        for start in range(0, rows, max(step, 1)):
            stop = min(start + step, rows)
            try:
                block = data[start:stop][:, indices]
            except OSError:
                self._locate_damage(data, first_row, name, None)
                raise
            out[start:stop] = block if self.scales is None else decode_counts(block, self.scales[indices],
                                                                              self.offsets[indices])

    def _locate_damage(self, data, first_row, name, wanted):
        """Raise RecordingError naming the first chunk (of column ``wanted[0]``, or of any: None) that cannot
        be read."""
        rows = data.shape[0]
        step = data.chunks[0] if data.chunks else max(rows, 1)
        for start in range(0, rows, step):
            stop = min(start + step, rows)
            try:
                data[start:stop] if wanted is None else data[start:stop, wanted[0]]
            except OSError as error:
                column = "" if wanted is None else f", column {self.columns[wanted[0]]}"
                raise RecordingError(f"{self.path}: damaged data in {name}, "
                                     f"{self._where(first_row + start, first_row + stop)}{column}: {error}; no "
                                     "row of it is used") from None

    def note_if_cut_short(self, out=None):
        """Write one line to ``out`` (default stderr) when the run did not end cleanly; the tools that read a
        recording call it, so a cut-short recording is never taken for a whole one unnoticed."""
        if not self.complete:
            print(f"note: {self.path}: {self.describe_end()}", file=sys.stderr if out is None else out)

    def require_rows(self):
        """RecordingError when the recording holds no row (its run was killed before its first flush): every
        reader refuses it in one line instead of failing on an empty array."""
        if self.rows == 0:
            why = ("" if self.complete else f" ({self.stopped_early})" if self.stopped_early else
                   " (its run was stopped before its first flush, within its first second: killed?)")
            raise RecordingError(f"{self.path}: the recording holds no rows, nothing to read{why}")

    def describe_end(self):
        """One line on how the recording ended, for the tools that read it."""
        if self.complete:
            return f"{self.rows} rows, complete"
        if self.stopped_early:
            return f"{self.rows} rows; the recording stopped early ({self.stopped_early}), its run went on"
        return (f"{self.rows} rows; the run did not end cleanly (killed?): its last flush interval (<= 1 s of "
                "wall time) and its summary are missing")


def lost_before(gaps, row):
    """Ticks lost before the ``row``-th recorded row (gaps (k, 2) [first tick, count], in order)."""
    lost = 0
    for first, count in gaps:
        if first <= row + lost:
            lost += int(count)
    return lost


def open_recording(path):
    """:class:`Recording` of ``path`` (RecordingError with the reason if it is not a readable recording)."""
    return Recording(path)
