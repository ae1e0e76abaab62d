"""dsp.realtime.heap_frozen: while a run goes on, a full garbage collection walks only what the run allocated.

A full collection walks every tracked object with the GIL held (0.2 s for a built run's, 1 s and more in a
long test process), and a link's receive and send threads are Python threads: a collection that long runs the
link watchdog (100 ms) out. What must hold: inside, the objects that existed are frozen (out of every
generation) and only newer ones are walked; overlapping uses unfreeze when the last ends; a garbage cycle
that existed is collected afterwards (tests/rt/test_session.py: a Session's run is frozen while its loop runs).
"""

import gc
import threading
import weakref

from dsp.realtime import heap_frozen


class Node:
    def __init__(self):
        self.other = self


def tracked():
    return len(gc.get_objects())  # the three generations: the frozen objects are in none


def test_inside_only_the_newer_objects_are_walked_and_after_everything_is_again():
    assert gc.get_freeze_count() == 0
    before = tracked()
    with heap_frozen():
        walked = tracked()  # what other threads of this process allocated since (a few, if any)
        assert gc.get_freeze_count() >= before - 100 and walked < before / 100
        young = [[] for _ in range(1000)]
        assert 1000 <= tracked() - walked < 1100
    assert gc.get_freeze_count() == 0 and tracked() >= before + 1000
    del young


def test_overlapping_uses_unfreeze_when_the_last_ends():
    inside, leave = threading.Event(), threading.Event()

    def other():
        with heap_frozen():
            inside.set()
            leave.wait(10)

    thread = threading.Thread(target=other)
    thread.start()
    assert inside.wait(10)
    with heap_frozen():
        pass
    assert gc.get_freeze_count() > 0  # the other use still runs: its objects stay frozen
    leave.set()
    thread.join(10)
    assert gc.get_freeze_count() == 0


def test_a_garbage_cycle_that_existed_is_collected_after():
    gc.collect()  # no collection due between the cycle's making and the freeze
    cycle = Node()
    gone = weakref.ref(cycle)
    del cycle
    with heap_frozen():
        gc.collect()
        assert gone() is not None  # frozen: never walked
    gc.collect()
    assert gone() is None

