"""Recording a run from the ring, on a non-real-time thread (the file format: hil.recording_file).

Rows are taken from the ring every ``poll_s`` and written as one part at
least every ``flush_s`` (default 1 s), each part and the index fsynced and
renamed into place, so a run ended any way keeps all but the last second and
its file opens in any HDF5 tool. A lapped recorder never shifts the time
axis: the lost stretch is recorded in /gaps and the next rows carry their own
tick times. At ``--pace fast`` the loop waits for the recorder instead
(backpressure), so fast sim recordings are complete and bit-identical for
one seed.

A recording that cannot go on (a full or failing disk) stops cleanly and the
run goes on: the file keeps every part flushed before (a readable recording,
not marked complete), the recorder keeps taking rows from the ring without
writing them (so a loop waiting for it never stalls), counts them in
``rows_not_recorded``, and :attr:`Recorder.error` holds the reason.
"""

import json
import platform
import threading
import time

import numpy as np

from hil.config import config_sections
from hil.layout import unit
from hil.recording_file import RecordingWriter


def versions():
    import h5py
    import numba
    import scipy

    from importlib.metadata import PackageNotFoundError, version

    try:
        ours = version("rotorsense")
    except PackageNotFoundError:
        ours = "source tree"
    return {"rotorsense": ours, "python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__, "numba": numba.__version__, "h5py": h5py.__version__}


class Recorder:
    """Appends every ring row to a recording (hil.recording_file) until :meth:`stop`.

    ``codings``: (scales, offsets) per column for a compact recording, None for full precision
    (hil.recording_file.RecordingWriter); ``attrs``: more index attributes (name -> value). Raises hil.recording_file.RecordingError before anything is written when the path cannot be
    recorded to (missing folder, another writer, an existing recording without ``overwrite``)."""

    def __init__(self, path, ring, config, rate_hz, poll_s=0.02, flush_s=1.0, loop_cpu=None, overwrite=False,
                 codings=None, attrs=None):
        self.path = path
        self.ring = ring
        self.poll_s = poll_s
        self.flush_s = flush_s
        self.error = None
        self._discarded = 0
        self.loop_cpu = loop_cpu
        self.confinement = {}
        width = ring.data.shape[1]
        columns = ring.columns or [f"c{i}" for i in range(width)]
        attrs = {"config": json.dumps(config_sections(config)), "versions": json.dumps(versions()), "rate_hz": rate_hz,
                 "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), **(attrs or {})}
        self.writer = RecordingWriter(path, columns, [unit(c) for c in columns], attrs, overwrite=overwrite,
                                      codings=codings)
        try:
            self.reader = ring.reader(tracks_consumption=True)
            self._stop = threading.Event()
            self._thread = threading.Thread(target=self._run, name="rt-recorder", daemon=True)
        except BaseException:  # (Ctrl-C here too) nobody else holds this writer: take its files back
            self.writer.discard()
            raise

    @property
    def rows_written(self):
        return self.writer.rows_written

    def start(self):
        self._thread.start()
        return self

    def _append(self):
        rows, lost = self.reader.read()
        if lost:
            first_kept = self.reader.position - rows.shape[0]
            self.writer.add_gap(first_kept - lost, lost)
        self.writer.append(rows)

    def _run(self):
        if self.loop_cpu is not None:
            from rt.diagnosis_worker import confine_to_other_cores

            self.confinement = confine_to_other_cores(self.loop_cpu)
        last_flush = time.monotonic()
        try:
            while not self._stop.wait(self.poll_s):
                self._append()
                if time.monotonic() - last_flush >= self.flush_s:
                    self.writer.flush()
                    last_flush = time.monotonic()
            self._append()
        except Exception as error:  # noqa: BLE001 - the stated policy: stop recording, the run goes on
            self._give_up(error)
            while not self._stop.wait(self.poll_s):
                self._discard()
            self._discard()

    @property
    def rows_not_recorded(self):
        """Rows taken from the ring that are not in the file: after a failure, and those the failure cut off."""
        return self._discarded + self.writer.rows_appended - self.writer.rows_written

    def _give_up(self, error):
        self.error = error
        self.writer.fail(error)  # its last index says why (a full disk), not left for a killed run

    def _discard(self):
        rows, _ = self.reader.read()  # rows the ring lapped are in reader.lost already
        self._discarded += rows.shape[0]

    def discard(self):
        """For a run that never started: remove the recording (nothing of a run is in it) and its lock."""
        self.writer.discard()

    def stop(self, summary=None):
        """Drain the ring, write the last part and the final index with the summary (None: a run that did not
        end cleanly, the recording not marked complete); returns rows written and lost (lapped). After a
        failure (:attr:`error`) the file stays as last flushed; nothing is raised."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        elif self.error is None:
            try:
                self._append()
            except Exception as error:  # noqa: BLE001 - as in the thread
                self._give_up(error)
        if self.error is None:
            try:
                self.writer.finish(summary)
            except Exception as error:  # noqa: BLE001 - as in the thread
                self._give_up(error)
        self.writer.abandon()  # the lock goes whatever happened
        return self.writer.rows_written, self.reader.lost
