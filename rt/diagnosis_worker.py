"""The lower-rate diagnosis thread: consumes the loop's ring on the other core.

This version computes what the status display and the summary need: the 1X
phasors (complex 0-peak amplitude, x(t) = Re(X e^{i theta(t)}) with theta the
shaft angle from the encoder zero mark) of the virtual and true displacement
of every actuator over the latest whole revolutions, the mean speed, and the
RMS. The unbalance estimators of the diagnosis issue plug into the same
thread.

It must not steal the loop's core: it pins itself to the other one(s) and
caps BLAS and numba threads at one (the loop issue measured a numpy matmul
thread with two BLAS threads making a compiled loop miss 1.8 % of deadlines
on this machine; `rt-bench` runs its busy diagnosis thread this way).
"""

import os
import threading

import numpy as np

from rt.rings import RingReader
from rt.safety import MODE_RUN

REVOLUTIONS = 8


def confine_to_other_cores(loop_cpu):
    """Pin the calling thread away from ``loop_cpu`` and cap BLAS / numba threads; returns what it got."""
    got = {}
    cores = sorted(os.sched_getaffinity(0) - {loop_cpu})
    if cores:
        try:
            os.sched_setaffinity(0, set(cores))
            got["cpus"] = cores
        except OSError as error:
            got["cpus"] = f"no ({error.strerror})"
    else:
        got["cpus"] = "no other core"
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
        got["blas_threads"] = 1
    except ImportError:
        got["blas_threads"] = "not capped (threadpoolctl missing)"
    try:
        import numba

        numba.set_num_threads(1)
        got["numba_threads"] = 1
    except (ImportError, ValueError):
        got["numba_threads"] = "not capped"
    return got


def one_x_phasors(rows, virtual_columns=range(4, 8), true_columns=range(8, 12), revolutions=REVOLUTIONS):
    """1X phasors over the whole revolutions in ``rows`` (ring rows), or None if fewer than two marks.

    Only rows the loop ran normally (safety mode RUN) count: a fault or the
    stop ramp moves the stacks by tens of micrometres.

    Returns dict with mean speed, its spread, the number of revolutions and
    complex phasors (m) of the virtual and true displacement per actuator.
    """
    running = np.flatnonzero(rows[:, 20] != MODE_RUN)
    if running.size:
        rows = rows[: running[0]]
    marks = np.flatnonzero(rows[:, 3] > 0.5)
    if marks.size < 2:
        return None
    start, stop = marks[max(0, marks.size - 1 - revolutions)], marks[-1]
    window = rows[start:stop]
    angle = np.unwrap(window[:, 2])
    basis = np.exp(-1j * angle)
    phasors = {}
    for kind, columns in (("virtual", virtual_columns), ("true", true_columns)):
        phasors[kind] = [complex(2.0 * np.mean(window[:, c] * basis)) for c in columns]
    return {"speed_rpm": float(window[:, 1].mean()), "speed_spread_rpm": float(np.ptp(window[:, 1])),
            "revolutions": int(min(revolutions, marks.size - 1)), **phasors}


class DiagnosisWorker:
    """Reads the ring every ``period_s`` and keeps the latest phasors in :attr:`latest`."""

    def __init__(self, ring, loop_cpu, period_s=0.25, extra_work=None, revolutions=REVOLUTIONS):
        self.reader = RingReader(ring)
        self.loop_cpu = loop_cpu
        self.period_s = period_s
        self.extra_work = extra_work
        self.revolutions = revolutions
        self.latest = None
        self.confinement = {}
        self.updates = 0
        self._stop = threading.Event()
        self._buffer = np.zeros((0, ring.data.shape[1]))
        self._keep = int(ring.capacity)
        self._thread = threading.Thread(target=self._run, name="rt-diagnosis", daemon=True)

    def start(self):
        self._thread.start()
        return self

    def stop(self):
        self._stop.set()
        self._thread.join()

    def _run(self):
        self.confinement = confine_to_other_cores(self.loop_cpu)
        while not self._stop.wait(self.period_s):
            rows, _ = self.reader.read()
            if rows.size:
                self._buffer = np.vstack([self._buffer, rows])[-self._keep:]
                result = one_x_phasors(self._buffer, revolutions=self.revolutions)
                if result is not None:
                    self.latest = result
                    self.updates += 1
            if self.extra_work is not None:
                self.extra_work()
