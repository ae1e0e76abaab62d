"""Recording a run to HDF5 from the ring, on a non-real-time thread.

File layout::

    /ticks            (n, columns) float64, one ring row per tick (hil.layout: names in attrs "columns",
                      units in "units")
    /gaps             (k, 2) int64, [first tick index, rows lost] for every stretch the recorder lost
    attrs             config (JSON), versions, rate_hz, created_utc, and at the end summary (JSON)

Rows are appended in chunks and the file is flushed at least every
``flush_s`` (default 1 s), so a killed run keeps all but the last second.
A lapped recorder never shifts the time axis: the lost stretch is recorded
in /gaps and the next rows carry their own tick times. At ``--pace fast``
the loop waits for the recorder instead (backpressure), so fast sim
recordings are complete and bit-identical for one seed.
"""

import json
import platform
import threading
import time
from dataclasses import asdict

import numpy as np

from hil.layout import unit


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
    """Appends every ring row to an HDF5 file until :meth:`stop`."""

    def __init__(self, path, ring, config, rate_hz, poll_s=0.02, flush_s=1.0, loop_cpu=None):
        import h5py

        self.path = path
        self.ring = ring
        self.reader = ring.reader(tracks_consumption=True)
        self.poll_s = poll_s
        self.flush_s = flush_s
        self.rows_written = 0
        self.error = None
        self.loop_cpu = loop_cpu
        self.confinement = {}
        # SWMR (single writer, multiple readers) keeps the file consistent at every flush:
        # a run killed between flushes leaves a readable file with all flushed ticks.
        self.file = h5py.File(path, "w", libver="latest")
        width = ring.data.shape[1]
        self.ticks = self.file.create_dataset("ticks", shape=(0, width), maxshape=(None, width), dtype="f8",
                                              chunks=(4096, width))
        self.gaps = self.file.create_dataset("gaps", shape=(0, 2), maxshape=(None, 2), dtype="i8", chunks=(256, 2))
        columns = ring.columns or [f"c{i}" for i in range(width)]
        self.ticks.attrs["columns"] = columns
        self.ticks.attrs["units"] = [unit(c) for c in columns]
        self.file.attrs["config"] = json.dumps(asdict(config))
        self.file.attrs["versions"] = json.dumps(versions())
        self.file.attrs["rate_hz"] = rate_hz
        self.file.attrs["created_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        self.file.attrs["rows_lost"] = 0
        self.file.attrs["summary"] = "{}"
        self.file.swmr_mode = True
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="rt-recorder", daemon=True)

    def start(self):
        self._thread.start()
        return self

    def _append(self):
        rows, lost = self.reader.read()
        if lost:
            first_kept = self.reader.position - rows.shape[0]
            self.gaps.resize(self.gaps.shape[0] + 1, axis=0)
            self.gaps[-1] = (first_kept - lost, lost)
        if rows.shape[0]:
            start = self.ticks.shape[0]
            self.ticks.resize(start + rows.shape[0], axis=0)
            self.ticks[start:] = rows
            self.rows_written += rows.shape[0]

    def _run(self):
        if self.loop_cpu is not None:
            from rt.diagnosis_worker import confine_to_other_cores

            self.confinement = confine_to_other_cores(self.loop_cpu)
        last_flush = time.monotonic()
        try:
            while not self._stop.wait(self.poll_s):
                self._append()
                if time.monotonic() - last_flush >= self.flush_s:
                    self.file.flush()
                    last_flush = time.monotonic()
            self._append()
        except Exception as error:  # noqa: BLE001 - reported by stop(), not lost on the thread
            self.error = error

    def stop(self, summary=None):
        """Drain the ring, store the summary, close the file; returns rows written and lost."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        else:
            self._append()
        if summary is not None:
            self.file.attrs["summary"] = json.dumps(summary)
        self.file.attrs["rows_lost"] = self.reader.lost
        self.file.close()
        if self.error is not None:
            raise self.error
        return self.rows_written, self.reader.lost
