"""The excited stretch of an rt-loop recording: the input and output records an identification step uses."""

from dataclasses import dataclass

import numpy as np

from diag.recording import DiagnosisInputError, load_recording
from dsp.excitation import excitation_end_s
from dsp.safety import MODE_RUN

TAIL_S = 0.2  # kept after the excitation ends: the response rings on


@dataclass(frozen=True)
class ExcitedRecords:
    """``inputs`` and ``outputs`` (n,) of the excited stretch at ``rate_hz``, and the run's config."""

    inputs: np.ndarray
    outputs: np.ndarray
    rate_hz: float
    config: object
    input_name: str
    output_name: str


def excited_records(path, input_column, output_column):
    """The two columns over the excitation window of the recording at ``path`` (DiagnosisInputError if unfit)."""
    ticks, columns, config = load_recording(path)
    exc = config.excitation
    if exc.kind == "none":
        raise DiagnosisInputError(f"{path}: recorded without an excitation ([excitation].kind = none): record "
                                  "one with rt-loop --excite chirp (docs/identification.md)")
    for name in (input_column, output_column):
        if name not in columns:
            raise DiagnosisInputError(f"{path}: no column {name!r} (columns: {', '.join(columns)})")
    rate = config.loop.rate_hz
    index = np.round(ticks[:, columns.index("time_s")] * rate).astype(np.int64)
    first = int(round(exc.start_s * rate))
    stop = int(round((excitation_end_s(exc) + TAIL_S) * rate))
    window = (index >= first) & (index < stop)
    if np.count_nonzero(window) < stop - first:
        raise DiagnosisInputError(f"{path}: the recording holds {np.count_nonzero(window)} of the excitation's "
                                  f"{stop - first} samples: the run ended early or the recorder lost rows (/gaps)")
    rows = ticks[window]
    bad = (rows[:, columns.index("safety_mode")] != MODE_RUN) | ~np.isfinite(rows[:, columns.index(input_column)]) | \
        ~np.isfinite(rows[:, columns.index(output_column)])
    if bad.any():
        raise DiagnosisInputError(f"{path}: {int(bad.sum())} samples of the excitation window were lost or ran in a "
                                  "fault: identify from a clean run")
    return ExcitedRecords(rows[:, columns.index(input_column)].copy(), rows[:, columns.index(output_column)].copy(),
                          rate, config, input_column, output_column)
