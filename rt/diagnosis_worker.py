"""The lower-rate diagnosis thread: consumes the loop's ring on the other core.

It computes what the status display and the summary need: the 1X phasors
(complex 0-peak amplitude, x(t) = Re(X e^{i theta(t)}) with theta the shaft
angle from the encoder zero mark) of the virtual and true displacement of
every actuator over the latest whole revolutions and the mean speed; and,
given a :class:`diag.live.LiveDiagnosis`, the unbalance diagnosis (phasor
windows, speed bins, detection, location, magnitude and phase against a
reference) as operating points arrive.

It must not steal the loop's core: it pins itself to the other one(s) and
caps BLAS and numba threads at one (the loop issue measured a numpy matmul
thread with two BLAS threads making a compiled loop miss 1.8 % of deadlines
on this machine; `rt-bench` runs its busy diagnosis thread this way).
"""

import os
import threading
import time

import numpy as np

from rt.rings import RingReader
from dsp.safety import MODE_RUN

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


def one_x_phasors(rows, ring, revolutions=REVOLUTIONS):
    """1X phasors over the whole revolutions in ``rows`` (ring rows, columns by ``ring``: a
    hil.layout.RingIndex), or None if fewer than two marks.

    Only rows the loop ran normally (safety mode RUN) count: a fault or the
    stop ramp moves the stacks by tens of micrometres.

    Returns dict with mean speed, its spread, the number of revolutions and
    complex phasors (m) of the virtual and true displacement per actuator.
    """
    running = np.flatnonzero(rows[:, ring.safety_mode] != MODE_RUN)
    if running.size:
        rows = rows[: running[0]]
    marks = np.flatnonzero(rows[:, ring.zero_mark] > 0.5)
    if marks.size < 2:
        return None
    start, stop = marks[max(0, marks.size - 1 - revolutions)], marks[-1]
    window = rows[start:stop]
    angle = np.unwrap(window[:, ring.angle])
    basis = np.exp(-1j * angle)
    phasors = {}
    for kind, first in (("virtual", ring.virtual), ("true", ring.true)):
        phasors[kind] = [complex(2.0 * np.mean(window[:, c] * basis)) for c in range(first, first + ring.actuators)]
    return {"speed_rpm": float(window[:, ring.speed].mean()), "speed_spread_rpm": float(np.ptp(window[:, ring.speed])),
            "revolutions": int(min(revolutions, marks.size - 1)), **phasors}


class DiagnosisWorker:
    """Reads the ring every ``poll_s``; every ``period_s`` refreshes :attr:`latest` (the live 1X phasors)
    and, with a :class:`diag.live.LiveDiagnosis`, :attr:`diagnosis` (the unbalance diagnosis).

    Polling faster than the display keeps a reader at ``--pace fast`` (20x real time fills a 4 s ring
    in 0.2 s) from being lapped; rows it still loses are counted in :attr:`rows_lost`. With
    ``tracks_consumption`` (a fast run that nobody records) the loop waits for it instead: nothing lost.
    """

    def __init__(self, ring, ring_index, loop_cpu, period_s=0.25, extra_work=None, revolutions=REVOLUTIONS, live=None,
                 poll_s=0.02, tracks_consumption=False):
        """``ring``: the loop's rt.rings.Ring; ``ring_index``: its columns (hil.layout.RingIndex)."""
        self.reader = RingReader(ring, tracks_consumption=tracks_consumption)
        self.ring_index = ring_index
        self.loop_cpu = loop_cpu
        self.period_s = period_s
        self.poll_s = min(poll_s, period_s)
        self.extra_work = extra_work
        self.revolutions = revolutions
        self.live = live
        self.latest = None
        self.diagnosis = None
        self.error = None
        self.confinement = {}
        self.updates = 0
        self._stop = threading.Event()
        self._recent = []  # chunks read since the last refresh, after the rows it kept
        self._keep = int(ring.capacity)
        self._thread = threading.Thread(target=self._run, name="rt-diagnosis", daemon=True)

    @property
    def rows_lost(self):
        return self.reader.lost

    def start(self):
        self._thread.start()
        return self

    def stop(self):
        """Stop after taking in every row the loop published (call once the loop has ended)."""
        self._stop.set()
        self._thread.join()

    def _run(self):
        self.confinement = confine_to_other_cores(self.loop_cpu)
        due = time.monotonic()
        try:
            while True:
                stopping = self._stop.wait(self.poll_s)
                self._take(*self.reader.read())
                if stopping or time.monotonic() >= due:
                    due = time.monotonic() + self.period_s
                    self._refresh()
                    if self.extra_work is not None:
                        self.extra_work()
                if stopping:
                    break
        except Exception as error:  # noqa: BLE001 - shown in the summary; the loop runs on regardless
            self.error = f"{type(error).__name__}: {error}"
            if self.reader.tracks_consumption:  # never hold a waiting loop back from a dead thread
                self.reader.tracks_consumption = False
                self.reader.ring.consumed[0] = np.iinfo(np.int64).max // 2

    def _take(self, rows, lost):
        if self.live is not None and (rows.size or lost):
            self.live.feed(rows, lost)
        if rows.size:
            self._recent.append(rows)

    def _refresh(self):
        if self._recent:
            buffer = np.concatenate(self._recent)[-self._keep:]  # at most the ring's capacity
            self._recent = [buffer]
            result = one_x_phasors(buffer, self.ring_index, revolutions=self.revolutions)
            if result is not None:
                self.latest = result
                self.updates += 1
        if self.live is not None:
            self.diagnosis = self.live.update()
