"""The rings a link driver shares with the DAQ-paced loop (rt.loop.run_link_loop), row by row.

The driver's rx thread pushes one input row per DAQ sample (after rows
marking a gap), the compiled loop consumes them and pushes one output row per
command; the tx thread gathers output rows into command blocks. A small int64
link-state vector carries the fault code and the loop's progress back.
"""

# PACE_LINK rings. Input row: DAQ sample index, arrival (CLOCK_MONOTONIC ns), lost flag, then the link frame
# (hil.layout). Output row: sample index, arrival of its input, then one command (V) per actuator.
IN_INDEX, IN_ARRIVAL, IN_LOST, IN_FRAME = 0, 1, 2, 3
OUT_INDEX, OUT_ARRIVAL, OUT_COMMAND = 0, 1, 2


def out_width(actuators):
    return OUT_COMMAND + int(actuators)


# link state (int64) shared with the driver's I/O thread: fault code (non-zero: the driver saw a fault, the
# loop goes to the safe state), how many input rows the loop consumed, the sample index it expects next, and
# whether the loop takes samples: 0 not yet (the rx thread keeps only the newest block: the samples of a DAQ
# that streamed before the loop was ready are skipped, not queued), 1 running, 2 ended.
L_FAULT, L_IN_CONSUMED, L_NEXT_INDEX, L_STARTED = range(4)
LINK_SIZE = 4
