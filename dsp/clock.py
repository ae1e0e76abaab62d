"""CLOCK_MONOTONIC and absolute-deadline sleep inside compiled code.

numba's nopython mode cannot call ``time.monotonic``; these intrinsics emit
direct calls to libc's ``clock_gettime`` and ``clock_nanosleep`` (POSIX,
resolved from the running process), so a loop can pace itself without
touching the interpreter, and functions using them still cache on disk.
"""

from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

CLOCK_MONOTONIC = 1  # Linux value
TIMER_ABSTIME = 1
NS_PER_S = 1_000_000_000


def _timespec_type():
    i64 = ir.IntType(64)
    return ir.LiteralStructType([i64, i64])


@intrinsic
def _clock_gettime_ns(typingctx):
    def codegen(context, builder, signature, args):
        i32 = ir.IntType(32)
        i64 = ir.IntType(64)
        timespec = _timespec_type()
        function = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(i32, [i32, timespec.as_pointer()]), "clock_gettime"
        )
        storage = cgutils.alloca_once(builder, timespec)
        builder.call(function, [ir.Constant(i32, CLOCK_MONOTONIC), storage])
        zero = ir.Constant(i32, 0)
        seconds = builder.load(builder.gep(storage, [zero, zero]))
        nanoseconds = builder.load(builder.gep(storage, [zero, ir.Constant(i32, 1)]))
        return builder.add(builder.mul(seconds, ir.Constant(i64, NS_PER_S)), nanoseconds)

    return types.int64(), codegen


@intrinsic
def _clock_nanosleep_until(typingctx, deadline_ns):
    def codegen(context, builder, signature, args):
        i32 = ir.IntType(32)
        i64 = ir.IntType(64)
        timespec = _timespec_type()
        function = cgutils.get_or_insert_function(
            builder.module,
            ir.FunctionType(i32, [i32, i32, timespec.as_pointer(), timespec.as_pointer()]),
            "clock_nanosleep",
        )
        storage = cgutils.alloca_once(builder, timespec)
        billion = ir.Constant(i64, NS_PER_S)
        zero = ir.Constant(i32, 0)
        builder.store(builder.sdiv(args[0], billion), builder.gep(storage, [zero, zero]))
        builder.store(builder.srem(args[0], billion), builder.gep(storage, [zero, ir.Constant(i32, 1)]))
        null = ir.Constant(timespec.as_pointer(), None)
        return builder.call(function, [ir.Constant(i32, CLOCK_MONOTONIC), ir.Constant(i32, TIMER_ABSTIME),
                                       storage, null])

    return types.int32(types.int64), codegen


@njit(cache=True, nogil=True)
def monotonic_ns():
    """CLOCK_MONOTONIC in integer nanoseconds."""
    return _clock_gettime_ns()


@njit(cache=True, nogil=True)
def sleep_until_ns(deadline_ns):
    """Sleep until CLOCK_MONOTONIC reaches ``deadline_ns`` (absolute); returns 0 or an errno."""
    return _clock_nanosleep_until(deadline_ns)


@njit(cache=True, nogil=True)
def wait_until_ns(deadline_ns, spin_ns):
    """Hybrid wait: sleep until ``spin_ns`` before the deadline, then spin on the clock.

    A pure spin under SCHED_FIFO is throttled by the kernel (50 ms per second
    by default); a pure sleep wakes up to the timer slack late. Returns the
    wake time in ns.
    """
    now = monotonic_ns()
    if deadline_ns - now > spin_ns:
        sleep_until_ns(deadline_ns - spin_ns)
    now = monotonic_ns()
    while now < deadline_ns:
        now = monotonic_ns()
    return now


def shrink_timer_slack(nanoseconds=1):
    """Ask Linux to wake the calling thread's sleeps within ``nanoseconds`` (default slack: 50 us).

    Needs no privileges; the I/O threads of the link drivers and the DAQ-paced loop use it, since
    their short polling sleeps otherwise last 50-100 us. Returns True if the kernel took it.
    """
    import ctypes
    import ctypes.util

    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    return libc.prctl(29, int(nanoseconds), 0, 0, 0) == 0  # PR_SET_TIMERSLACK
