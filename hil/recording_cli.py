"""``rt-recording``: look at an rt-loop recording, or move it so every HDF5 tool still reads it.

    rt-recording info run.h5             # rows, how it ended, columns, coding, parts
    rt-recording mv run.h5 renamed.h5    # index and parts folder, the index rewritten for the new name

Exits 0 on success, 2 with a one-line reason on bad input.
"""

import argparse
import sys

from dsp.pipes import quiet_on_closed_pipe
from hil.recording_file import RecordingError, open_recording, parts_folder
from hil.recording_move import move_recording


def parser():
    p = argparse.ArgumentParser(
        prog="rt-recording",
        description="Look at an rt-loop recording (info), or move or rename one (mv) so that plain h5py and every "
                    "HDF5 tool still read its rows: a recording is an index (run.h5) and its parts folder "
                    "(run.h5.parts), and the index names the folder.",
        epilog="Exit status: 0 done, 2 bad input (one line naming the file; nothing moved).")
    steps = p.add_subparsers(dest="step", required=True, metavar="{info,mv}")
    info = steps.add_parser("info", help="rows, how the recording ended, its columns and coding",
                            epilog="Exit status: 0 done, 2 not a readable recording (one line).")
    info.add_argument("recording", help="the index file (run.h5)")
    move = steps.add_parser("mv", help="rename or move a recording within one file system",
                            epilog="Exit status: 0 moved, 2 bad input (one line; nothing moved).")
    move.add_argument("source", help="the index file (run.h5); its parts folder (run.h5.parts) moves with it")
    move.add_argument("target", help="the new index file name, or a folder to move it into")
    return p


@quiet_on_closed_pipe
def main(argv=None):
    args = parser().parse_args(argv)
    try:
        if args.step == "mv":
            target = move_recording(args.source, args.target)
            print(f"moved {args.source} and {parts_folder(args.source).name} to {target} and "
                  f"{parts_folder(target).name}")
            return 0
        recording = open_recording(args.recording)
        print(f"{recording.path}: {recording.describe_end()}; {recording.rate_hz:g} Hz, {recording.format}, "
              f"{recording.coding}")
        print(f"columns ({len(recording.columns)}): {', '.join(recording.columns)}")
        if recording.gaps.size:
            print(f"gaps: {recording.gaps.shape[0]}, {int(recording.gaps[:, 1].sum())} rows lost")
        return 0
    except RecordingError as error:
        print(f"rt-recording: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
