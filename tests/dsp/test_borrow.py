"""dsp.borrow: a borrowed array is the caller's data without an owner, and borrowing leaks and frees nothing."""

import enum
import sys
from collections import namedtuple

import numpy as np
import pytest
from llvmlite import ir
from numba import njit, types
from numba.core.errors import TypingError
from numba.core.runtime import _nrt_python, rtsys
from numba.extending import intrinsic

from dsp.borrow import borrowed

Inner = namedtuple("Inner", "array gain")
Outer = namedtuple("Outer", "first count inner")


@intrinsic
def _owner_address(typingctx, array):
    """The array's meminfo pointer as an integer (0: no owner): what numba counts references on."""
    def codegen(context, builder, signature, args):
        meminfo = context.make_array(signature.args[0])(context, builder, value=args[0]).meminfo
        return builder.ptrtoint(meminfo, ir.IntType(64))

    return types.int64(array), codegen


@njit
def _write_through_borrowed(values):
    view = borrowed(values)
    for k in range(view.shape[0]):
        view[k] = 2.0 * k
    return view.shape[0], view.ndim


@njit
def _owners(values):
    return _owner_address(values), _owner_address(borrowed(values))


@njit
def _owners_in_tuple(outer):
    view = borrowed(outer)
    return (_owner_address(view.first), _owner_address(view.inner.array), view.count, view.inner.gain,
            view.inner.array[1, 2])


@njit
def _sum_of_borrowed_rows(matrix):
    view = borrowed(matrix)
    total = 0.0
    scratch = np.zeros(view.shape[1])  # a local allocation beside the borrowed view: freed as usual
    for k in range(view.shape[0]):
        row = view[k]  # a view of a borrowed array has no owner either
        for j in range(row.shape[0]):
            scratch[j] += row[j]
    for j in range(scratch.shape[0]):
        total += scratch[j]
    return total, _owner_address(view[0])


def test_a_borrowed_array_is_the_callers_data():
    values = np.zeros(5)
    assert _write_through_borrowed(values) == (5, 1)
    np.testing.assert_array_equal(values, [0.0, 2.0, 4.0, 6.0, 8.0])


def test_a_borrowed_array_has_no_owner_and_the_original_keeps_its_own():
    owned, borrowed_owner = _owners(np.zeros(3))
    assert owned != 0
    assert borrowed_owner == 0


def test_every_array_of_nested_named_tuples_is_borrowed_and_scalars_are_kept():
    matrix = np.arange(12.0).reshape(3, 4)
    first_owner, inner_owner, count, gain, element = _owners_in_tuple(
        Outer(np.ones(2), 7, Inner(matrix, 0.25)))
    assert (first_owner, inner_owner) == (0, 0)
    assert (count, gain, element) == (7, 0.25, matrix[1, 2])


def test_borrowing_leaks_no_reference_and_frees_nothing_twice():
    matrix = np.arange(6.0).reshape(2, 3)
    _sum_of_borrowed_rows(matrix)  # compiled outside the counts
    references = sys.getrefcount(matrix)
    _nrt_python.memsys_enable_stats()
    try:
        before = rtsys.get_allocation_stats()
        for _ in range(100):
            total, row_owner = _sum_of_borrowed_rows(matrix)
        after = rtsys.get_allocation_stats()
    finally:
        _nrt_python.memsys_disable_stats()
    assert total == pytest.approx(15.0, abs=0.0) and row_owner == 0
    assert sys.getrefcount(matrix) == references
    # two owners a call: the one numba makes for the matrix passed from Python, and the scratch array
    assert after.alloc - before.alloc == 200
    assert after.free - before.free == 200
    assert after.mi_alloc - before.mi_alloc == after.mi_free - before.mi_free


@njit
def _borrow_with_a_string(values, name):
    view = borrowed((values, name))
    return view[0].shape[0]


def test_what_numba_counts_other_than_arrays_is_refused_by_name():
    # a string handed back as it came would be counted down once more than up: freed early
    with pytest.raises(TypingError, match=r"borrowed\(\) takes arrays.*member 1 \(from 0\) of the value is unicode_type"):
        _borrow_with_a_string(np.zeros(2), "stack")


class _Mode(enum.IntEnum):
    RUN = 2


@njit
def _borrow_with_uncounted_members(values, mode, nothing):
    view = borrowed((values, mode, nothing, 1.5, True))
    return _owner_address(view[0]), view[1] == _Mode.RUN, view[2] is None, view[3], view[4]


def test_values_numba_never_counts_pass_through_unchanged():
    assert _borrow_with_uncounted_members(np.zeros(2), _Mode.RUN, None) == (0, True, True, 1.5, True)
