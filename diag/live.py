"""Diagnosis as the loop runs: ring rows in, phasor windows, speed bins and diagnosis results out.

:class:`LiveDiagnosis` is fed the rows the diagnosis thread reads from the
loop's ring (same columns as a recording). Whenever ``window_revolutions``
more zero marks have arrived it takes the window's phasors exactly as
``rt-diag`` does (:func:`diag.recording.phasor_windows`) and bins them by
speed; :meth:`update` runs :func:`diag.pipeline.diagnose_points` against the
reference's operating points. Rows the ring lost to a lapped reader break the
window they fall into: it is discarded and counted, never bridged.
"""

import numpy as np

from diag.estimation import InfluenceCache
from diag.phasors import SpeedBins
from diag.pipeline import diagnose_points
from diag.recording import DiagnosisInputError, load_reference, phasor_windows, reference_document


class LiveDiagnosis:
    """State of the live diagnosis of one run; not thread-safe (one consumer: the diagnosis thread).

    ``config``: the run's RigConfig (its [diagnosis] section and the
    filters to compensate); ``columns``: the ring's column names;
    ``reference_points``: operating points of the reference, or None.
    """

    def __init__(self, config, rotor, columns, reference_points=None, reference_path=""):
        self.config = config
        self.settings = config.diagnosis
        self.rotor = rotor
        self.columns = list(columns)
        self.reference = reference_points
        self.reference_path = reference_path
        self.closed_loop = self.settings.closed_loop_with(config.controller.mode)
        self.bins = SpeedBins(self.settings.bin_rpm, self.settings.max_spread_rpm)
        self.windows_broken = 0  # windows discarded because ring rows were lost inside them
        self.rows_lost = 0
        self.result = None
        self.changed = False
        self._cache = InfluenceCache(rotor, size=64)
        self._mark = self.columns.index("zero_mark")
        self._pending = np.zeros((0, len(self.columns)))

    @classmethod
    def from_reference_file(cls, config, rotor, columns, path):
        """With the operating points of a recording or saved reference (:func:`diag.recording.load_reference`)."""
        points, _ = load_reference(path, config)
        return cls(config, rotor, columns, points, str(path))

    def reference_document(self):
        """This run's operating points as a reference file's content (``rt-loop --save-reference``)."""
        return reference_document(self.bins.points(self.settings.min_windows), self.config, self.bins.dropped)

    def feed(self, rows, lost=0):
        """Take newly read ring rows (k, columns); ``lost`` rows went missing just before them."""
        if lost:
            self.rows_lost += int(lost)
            if np.any(self._pending[:, self._mark] > 0.5):
                self.windows_broken += 1
            self._pending = self._pending[:0]
        if rows.shape[0] == 0:
            return
        self._pending = np.concatenate([self._pending, rows]) if self._pending.size else rows.copy()
        marks = np.flatnonzero(self._pending[:, self._mark] > 0.5)
        if marks.size == 0:  # no window starts before a zero mark (standing still keeps nothing)
            self._pending = self._pending[:0]
            return
        self._pending = self._pending[marks[0]:]
        marks = marks - marks[0]
        revolutions = self.settings.window_revolutions
        whole = (marks.size - 1) // revolutions
        if whole < 1:
            return
        last = marks[whole * revolutions]
        for window in phasor_windows(self._pending[:last + 1], self.columns, self.config, self.settings.sensors,
                                     revolutions, self.rotor, voltages=self.settings.voltages):
            self.changed |= self.bins.add(window)
        self._pending = self._pending[last:]

    def update(self):
        """Re-estimate if new windows were kept since the last call; returns the current result dict."""
        if self.result is not None and not self.changed:
            return self.result
        self.changed = False
        s = self.settings
        case = self.bins.points(s.min_windows)
        out = {"status": "", "reference": self.reference_path or None, "method": s.method,
               "closed_loop": self.closed_loop, "windows_dropped": self.bins.dropped,
               "windows_broken_by_ring_loss": self.windows_broken,
               "operating_points_seen": [{"speed_rpm": p.speed_rpm, "windows": p.windows} for p in case]}
        if self.reference is None:
            out["status"] = "no reference (rt-loop --reference REF.h5|REF.json): operating points only"
        else:
            try:
                out.update(diagnose_points(self.rotor, case, self.reference, method=s.method,
                                           candidates=s.candidates, closed_loop=self.closed_loop,
                                           two_unbalances=s.two_unbalances, threshold=s.threshold,
                                           bin_rpm=s.bin_rpm, influence_cache=self._cache, sensors=s.sensors))
                out["status"] = "estimated"
            except DiagnosisInputError as error:
                out["status"] = f"waiting: {error}"
        self.result = out
        return out
