"""Memory fences inside compiled code, for data shared with another thread or process without a lock.

numba has no atomics. These intrinsics emit LLVM ``fence`` instructions: the
optimiser never moves a load or store across one (it is a compiler barrier),
and the CPU gets the barrier the ordering needs (on x86-64 an acquire or
release fence costs nothing: the hardware keeps loads in order and stores in
order; on ARM it is a ``dmb``). The single-producer single-consumer rings of
:mod:`rt.rings` and :mod:`drivers.shm_ring` are built on them: the producer
writes, ``release_fence()``, then publishes; the consumer reads the publication,
``acquire_fence()``, then the data.
"""

from numba import njit, types
from numba.extending import intrinsic


@intrinsic
def _fence_release(typingctx):
    def codegen(context, builder, signature, args):
        builder.fence("release")
        return context.get_dummy_value()

    return types.void(), codegen


@intrinsic
def _fence_acquire(typingctx):
    def codegen(context, builder, signature, args):
        builder.fence("acquire")
        return context.get_dummy_value()

    return types.void(), codegen


@njit(cache=True, nogil=True, inline="always")
def release_fence():
    """Every store before this one is visible to another core before any store after it."""
    _fence_release()


@njit(cache=True, nogil=True, inline="always")
def acquire_fence():
    """No load after this one is done before the loads before it."""
    _fence_acquire()
