"""Every command's output piped into a reader that stops early (``rt-doctor --json | head``) ends quietly.

Python turns the closed pipe into a BrokenPipeError traceback, at the write or again when the interpreter
flushes stdout on its way out. :func:`quiet_on_closed_pipe` wraps a command's ``main``: on a closed stdout it
points stdout at /dev/null (so the last flush has somewhere to go) and returns :data:`EXIT_CLOSED_PIPE`,
the status a shell reports for a process ended by SIGPIPE. It lives here, in the lowest layer, because the
commands of every layer use it.
"""

import functools
import os
import sys

EXIT_CLOSED_PIPE = 141  # 128 + SIGPIPE


def _stdout_closed():
    """True when stdout is a pipe whose reader has gone (a write to it would raise EPIPE)."""
    import select
    import stat

    try:
        fd = sys.stdout.fileno()
        if not stat.S_ISFIFO(os.fstat(fd).st_mode):
            return False
        poller = select.poll()
        poller.register(fd, select.POLLOUT)
        return any(events & select.POLLERR for _, events in poller.poll(0))
    except (OSError, ValueError, AttributeError):  # no stdout descriptor at all
        return True


def quiet_on_closed_pipe(main):
    """``main`` (any signature) that returns :data:`EXIT_CLOSED_PIPE` instead of raising on a closed stdout."""

    @functools.wraps(main)
    def wrapped(*args, **kwargs):
        try:
            status = main(*args, **kwargs)
            sys.stdout.flush()
            return status
        except BrokenPipeError:
            if not _stdout_closed():
                raise  # another pipe or socket broke (a --summary-json FIFO, a bus): not ours to hide
            try:
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, sys.stdout.fileno())
            except (OSError, ValueError):  # no stdout descriptor at all: nothing left to flush into
                pass
            return EXIT_CLOSED_PIPE

    return wrapped
