"""Experiments from Python: one run of the loop as a function call, with what rt-loop's summary holds.

    from hil.config import RigConfig
    from rt.session import run

    config = RigConfig().replace("loop", pace="fast", duration_s=3.0).replace("controller", mode="fxlms")
    result = run(config, record="run.h5")
    result.summary["actuators"]                                   # what --summary-json writes, per actuator
    result.reference                                              # this run's operating points (--save-reference)

:class:`Session` builds everything the configured run needs up front (a
bad config, reference or output path is a ``ConfigError`` / ``ValueError``
/ ``OSError`` before any tick runs), then :meth:`Session.run` runs the
compiled loop on its own thread with the diagnosis thread and the recorder
beside it, calling ``status`` with the live status about ``status_hz``
times a second, and returns a :class:`RunResult`. rt-loop is this plus flag
parsing and printing.
"""

import json
import time
from dataclasses import dataclass

from diag import estimation, phasors
from diag.live import LiveDiagnosis
from hil.config import overlay
from hil.rig import chain_taps, rig_description
from rt import loop
from rt.build import build
from rt.diagnosis_worker import DiagnosisWorker
from rt.recorder import Recorder
from dsp.realtime import heap_frozen, loop_cpu
from rt.runner import LoopRun

RECORD_PRECISIONS = ("compact", "full")


def warm_diagnosis(live):
    """Load the compiled kernels the diagnosis thread will call (phasors; with a reference, the estimators),
    so that none is compiled while the loop runs: a compile holds the GIL, and a link driver's I/O threads
    stalled past the link watchdog latch a fault no one injected."""
    phasors.warm_kernels()
    if live is not None and getattr(live, "reference", None) is not None:
        estimation.warm_kernels()


@dataclass(frozen=True)
class RunResult:
    """``summary``: exactly what ``rt-loop --summary-json`` writes (a JSON-ready dict: ticks, timing,
    faults, per-actuator rms, 1X, diagnosis, link, and ``recording`` {file, rows, rows_lost, error,
    rows_not_recorded} when recorded: ``error`` the reason the recording stopped early, None if it did
    not); ``reference``: the run's operating points as a saved reference's content; ``privileges``: the
    real-time setup the loop got."""

    summary: dict
    reference: dict
    privileges: dict

    @property
    def faults(self):
        return self.summary["faults"]

    @property
    def exit_status(self):
        """rt-loop's exit status of this run: 0 ended normally (faults cleared during it included), 1 ended with
        a latched safety fault, 3 ran to its end but its recording stopped early (the file holds the rows up
        to there)."""
        if any(not fault.get("cleared", False) for fault in self.faults):  # summaries before "cleared": latched
            return 1
        recording = self.summary.get("recording")
        return 3 if recording and recording.get("error") else 0


def check_compact_duration(config):
    """ValueError when a compact recording's time column (int32 ticks) cannot hold the run (59.7 h at 10 kHz)."""
    from hil.recording_file import COUNT_HIGHEST

    ticks = config.loop.duration_s * config.loop.rate_hz
    if ticks > COUNT_HIGHEST:
        raise ValueError(f"a compact recording holds at most {COUNT_HIGHEST} ticks ({COUNT_HIGHEST / config.loop.rate_hz / 3600:.1f} h "
                         f"at {config.loop.rate_hz:g} Hz), the run is {config.loop.duration_s:g} s: use "
                         "--record-precision full")


class Session:
    """One configured run of the loop: built at construction, run once by :meth:`run`.

    ``record``: a recording path (hil.recording_file: ``PATH`` and ``PATH.parts/``) to record every tick to
    (None: no recording); ``overwrite``: replace a recording already there (otherwise refused, like a path
    another process records to: hil.recording_file.RecordingError, before anything runs); ``record_precision``:
    "compact" (int32 counts at the rig's ADC resolutions, hil.layout.RigLayout.recording_codings) or "full"
    (float64). The driver is closed when
    the run ends, or by :meth:`close` if it never runs.
    """

    def __init__(self, config, record=None, overwrite=False, record_precision="compact"):
        if record_precision not in RECORD_PRECISIONS:
            raise ValueError(f"record_precision must be one of {', '.join(RECORD_PRECISIONS)}, got "
                             f"{record_precision!r}")
        self.config = config
        self.record = record
        self.record_precision = record_precision
        self._ran = False
        self._running = None
        self.recorder = None
        self.setup = build(config, open_link=False)  # a link driver opens last, below: no sample streams before
        try:
            self.setup.compile_kernel()  # a link driver's: compiled already (rt.build)
            self.live = self._live_diagnosis()
            if record:
                codings = None
                if record_precision == "compact":
                    check_compact_duration(config)
                    codings = self.setup.layout.recording_codings(config.loop.rate_hz)
                # the built config: its specs as build read them (pinned once), so the recording keeps what ran
                attrs = {"selfsense_taps": chain_taps(self.setup.config),  # what the virtual displacement went through
                         "rig_description": json.dumps(rig_description(self.setup.config))}
                # the run's config as built: the watchdogs it derived stated (a replay of it bridges what it bridged)
                self.recorder = Recorder(record, self.setup.ring, self.setup.config, config.loop.rate_hz,
                                         loop_cpu=loop_cpu(),
                                         overwrite=overwrite, codings=codings, attrs=attrs)
                self.setup.timing[loop.T_BACKPRESSURE] = 1
            warm_diagnosis(self.live)  # before the loop: no compile of the diagnosis thread's holds the GIL mid-run
            self.setup.open_driver()  # last: a streaming link fills its input ring from here on
        except BaseException:
            self.close()
            raise

    def _live_diagnosis(self):
        setup = self.setup
        config = setup.config  # as built: the command delay it states is the one commands went through
        if config.diagnosis.reference:
            return LiveDiagnosis.from_reference_file(config, setup.rotor, setup.ring.columns,
                                                     config.diagnosis.reference)
        return LiveDiagnosis(config, setup.rotor, setup.ring.columns)

    def close(self):
        """Release the driver, and remove the recording of a run that never ran (idempotent)."""
        self.setup.driver.close()
        if self.recorder is not None and not self._ran:
            self.recorder.discard()  # no run, no recording: nothing left to block the path
            self.recorder = None

    def run(self, status=None, on_privileges=None):
        """Run to the end (or Ctrl-C: the stop ramp) and return the :class:`RunResult`.

        ``status(dict)``: called with :meth:`rt.runner.LoopRun.status` at ``[loop].status_hz``;
        ``on_privileges(dict)``: called once with the real-time setup the loop thread got. Whatever ends
        the run (an exception from a callback too), the loop is stopped, the driver closed, the diagnosis
        thread joined and the recording closed before this returns or raises.
        """
        if self._ran:
            raise RuntimeError("a Session runs once: make a new one for the next run")
        self._ran = True
        config, setup = self.config, self.setup
        worker = running = None
        completed = False
        # frozen until the link's I/O threads have ended (the stop ramp of an exception's path too): no full
        # garbage collection holds them for 0.2 s or more (dsp.realtime.heap_frozen)
        with heap_frozen():
            try:
                if self.recorder is not None:
                    self.recorder.start()
                # Nobody records a fast run: let the loop wait for the diagnosis thread rather than lap it.
                waits_for_diagnosis = self.recorder is None and config.loop.pace == "fast"
                if waits_for_diagnosis:
                    setup.timing[loop.T_BACKPRESSURE] = 1
                worker = DiagnosisWorker(setup.ring, setup.layout.ring, loop_cpu(), period_s=config.diagnosis.period_s,
                                         revolutions=config.diagnosis.revolutions, live=self.live,
                                         tracks_consumption=waits_for_diagnosis).start()
                running = LoopRun(setup, realtime=config.loop.pace == "realtime", diagnosis=worker).start()
                self._running = running
                self._watch(running, status, on_privileges, 1.0 / config.loop.status_hz)
                running.wait()
                completed = True
            finally:
                if running is not None and running.running:  # an exception on this side: the stop ramp, then end
                    running.request_stop()
                    running.join()
                self.setup.driver.close()  # a link driver's I/O threads end here
                if worker is not None:
                    worker.stop()  # takes in every row the loop published: the summary's 1X and diagnosis
                if not completed and self.recorder is not None:
                    self.recorder.stop()
        summary = running.summary()
        if self.recorder is not None:
            written, lost = self.recorder.stop(summary)
            error = self.recorder.error
            writer = self.recorder.writer
            summary["recording"] = {"file": str(self.record), "rows": written, "rows_lost": lost,
                                    "error": None if error is None else writer.stopped_early,
                                    "rows_not_recorded": self.recorder.rows_not_recorded,
                                    "precision": self.record_precision, "bytes": writer.bytes_on_disk,
                                    "values_saturated": int(writer.saturated.sum())}
        return RunResult(summary=summary, reference=self.live.reference_document(), privileges=running.privileges)

    def request_stop(self):
        """Ask for the stop ramp (as Ctrl-C does), also before :meth:`run` (the loop then ramps down from its
        first tick); False once the loop has ended (nothing left to stop)."""
        running = self._running
        if running is not None and not running.running:
            return False
        self.setup.control[loop.K_STOP] = 1
        return True

    def clear_fault(self):
        """Clear the running loop's latched safety fault (:meth:`rt.runner.LoopRun.clear_fault`); the fault
        cleared, or None if none was latched or the loop is not running."""
        running = self._running
        return running.clear_fault() if running is not None and running.running else None

    @staticmethod
    def _watch(running, status, on_privileges, period_s):
        """Call the callbacks while the loop runs; Ctrl-C requests the stop ramp."""
        announced = False
        try:
            while running.running:
                time.sleep(period_s)
                if not announced and running.privileges and on_privileges is not None:
                    on_privileges(running.privileges)
                    announced = True
                if status is not None:
                    status(running.status())
        except KeyboardInterrupt:
            running.request_stop()  # ramps the stacks down at the slew limit


def run(config, duration_s=None, record=None, reference=None, status=None, overwrite=False,
        record_precision="compact"):
    """One run of ``config`` (``duration_s`` and ``reference``, a recording or saved reference of the same
    speeds, override its [loop] and [diagnosis] fields); returns the :class:`RunResult`."""
    config = overlay(config, duration_s=None if duration_s is None else float(duration_s),
                     reference=None if reference is None else str(reference))
    return Session(config, record=record, overwrite=overwrite, record_precision=record_precision).run(status=status)
