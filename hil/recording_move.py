"""Moving or renaming a recording so that every reader still finds its rows (``rt-recording mv``).

An index maps its rows through a virtual dataset whose sources are named
relative to the index: ``run.h5.parts/part-000000.h5``. Moved together,
index and folder still read through rotorsense's reader (it finds the
folder by the index's name), but renamed, plain h5py and every other HDF5
tool look for the old folder name and read the fill value (NaN) instead of
the rows, silently. :func:`move_recording` renames both and rewrites the
index's source names for the new folder, atomically, under the recording's
lock; a copy to another disk is ``cp -r`` of both followed by this on the copy.
"""

import contextlib
import errno
import fcntl
import os
from pathlib import Path

from hil.recording_file import (DIGEST_ATTR, LOCK_NAME, RecordingError, index_digest, open_recording, parts_folder,
                                recording_exists)


def _rewritten_index(source_index, old_prefix, new_prefix, out):
    """Write into the open HDF5 file ``out`` the index ``source_index`` (an open h5py.File) with its virtual
    sources under ``old_prefix`` renamed to ``new_prefix``."""
    import h5py

    ticks = source_index["ticks"]
    if ticks.is_virtual:
        layout = h5py.VirtualLayout(shape=ticks.shape, dtype=ticks.dtype)
        for mapping in ticks.virtual_sources():
            (first, _), (last, _) = mapping.vspace.get_select_bounds()
            name = mapping.file_name.replace("%%", "%")
            if name.startswith(old_prefix):
                name = new_prefix + name[len(old_prefix):]
            rows = last - first + 1
            layout[first:last + 1] = h5py.VirtualSource(name.replace("%", "%%"), mapping.dset_name,
                                                        shape=(rows, ticks.shape[1]))
        copied = out.create_virtual_dataset("ticks", layout, fillvalue=ticks.fillvalue)
    else:  # an empty recording (no source yet) or a single-file one (format 1): copied as it is
        copied = out.create_dataset("ticks", data=ticks[...], dtype=ticks.dtype)
    for key, value in ticks.attrs.items():
        copied.attrs[key] = value
    for name in source_index:
        if name != "ticks":
            source_index.copy(name, out)
    for key, value in source_index.attrs.items():
        out.attrs[key] = value
    if DIGEST_ATTR in source_index.attrs:
        out.attrs[DIGEST_ATTR] = index_digest(out)


def move_recording(source, target):
    """Rename recording ``source`` (its index and its parts folder) to ``target``; returns the target's Path.

    RecordingError, before anything moves, when ``source`` is no readable recording, is being recorded, or
    ``target`` (or its parts folder) exists or is on another file system (copy both with ``cp -r``, then move
    the copy).
    """
    import h5py

    source, target = Path(source), Path(target)
    if target.is_dir():
        target = target / source.name
    open_recording(source)  # RecordingError naming what is wrong with it
    if recording_exists(target) or parts_folder(target).exists():
        raise RecordingError(f"{target}: a recording (or its parts folder) is there already; remove it or give "
                             "another name")
    if not target.parent.is_dir():
        raise RecordingError(f"{target}: no such folder {target.parent}")
    old_folder, new_folder = parts_folder(source), parts_folder(target)
    lock = None
    if old_folder.is_dir():
        lock = os.open(old_folder / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            os.close(lock)
            if error.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise RecordingError(f"{source}: another process is recording to it; move it once it has ended") \
                    from None
            raise
    try:
        temporary = target.with_name(target.name + ".moving.tmp")
        try:
            with h5py.File(source, "r") as old, h5py.File(temporary, "w") as new:
                _rewritten_index(old, f"{old_folder.name}/", f"{new_folder.name}/", new)
            with open(temporary, "rb+") as handle:
                os.fsync(handle.fileno())
            if old_folder.is_dir():
                os.rename(old_folder, new_folder)
            os.rename(temporary, target)
        except OSError as error:
            with contextlib.suppress(OSError):
                temporary.unlink()
            if new_folder.is_dir() and not old_folder.exists():
                os.rename(new_folder, old_folder)  # put the folder back: the old index still names it
            if error.errno == errno.EXDEV:
                raise RecordingError(f"{target}: on another file system than {source}; copy both (cp -r {source} "
                                     f"{old_folder} DEST/) and move the copy") from None
            raise RecordingError(f"cannot move {source} to {target}: {error.strerror}") from None
        source.unlink()
        for folder in {source.parent, target.parent}:
            fd = os.open(folder, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
    finally:
        if lock is not None:
            fcntl.flock(lock, fcntl.LOCK_UN)
            os.close(lock)
    return target

