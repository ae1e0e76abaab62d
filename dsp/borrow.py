"""Borrowed arrays: views of a function's parameters that carry no reference count, for a run's inner loop.

numba counts a reference to an array every time a function takes one:
each array a compiled call receives (and each array a function inlined with
``inline="always"`` binds, or takes out of a tuple) costs a call to
``NRT_incref`` and one to ``NRT_decref``, each an atomic add on the array's
owner. At 10 kHz that was the loop's glue and more: the controller side of a
tick made about 130 such calls (85 of them binding :func:`rt.loop.process_sample`'s
tuples), 42 % of its time (rt-bench --parts side by side with the build before, BENCHMARKS.md,
"Borrowed arrays").

``borrowed(value)`` returns the same array, or the same (named) tuple with
every array in it, with its owner pointer (the meminfo) set to null: the
same data, shape and type, and numba's reference counting of a null owner is
a test and a return. The rule that makes this safe: **borrow only what a
caller owns for longer than the borrowed views are used** -- a function's
own parameters (its caller holds them until it returns), never an array the
function allocated itself (numba frees a local array after its last use,
which the borrowing would be). A borrowed array must not be returned,
stored in a longer-lived container, or resized; nothing in the loops does.
The array's ``parent`` (the Python object a whole array passed from Python
came from) is kept as it is: only such an array, boxed back to Python by
mistake, would be safe (it is the caller's own); a view, or an array made in
compiled code, would box into a numpy array without an owner.

What can be borrowed: arrays, and (named) tuples, nested, of arrays and of
values numba never counts references on (numbers, booleans, records, enum
members, None, datetimes, pointers, char sequences, optional numbers).
Anything else (a string, a list, a typed dict, a jitclass, an optional
array) is refused when the call is compiled: a value numba counts, handed
back as it came, would be counted down once more than up, and freed early.
"""

from numba import types
from numba.core import cgutils
from numba.core.errors import TypingError
from numba.extending import intrinsic

_NOT_COUNTED = (types.Number, types.Boolean, types.Record, types.NoneType, types.NPDatetime, types.NPTimedelta,
                types.CPointer, types.CharSeq)


def _refuse_what_cannot_be_borrowed(value_type, where="the value"):
    """Raise a TypingError naming the first member of ``value_type`` that is neither an array nor uncounted."""
    if isinstance(value_type, (types.Array,) + _NOT_COUNTED):
        return
    if isinstance(value_type, types.Optional) and isinstance(value_type.type, _NOT_COUNTED):
        return
    if isinstance(value_type, types.EnumMember) and isinstance(value_type.dtype, _NOT_COUNTED):
        return  # an enum member is its value (an int member: an int; a str member would be counted)
    if isinstance(value_type, types.BaseTuple):
        for position, member in enumerate(value_type.types):
            _refuse_what_cannot_be_borrowed(member, f"member {position} (from 0) of {where}")
        return
    raise TypingError(f"borrowed() takes arrays and values numba never counts references on (numbers, booleans, "
                      f"records, enum members, None, ...), and tuples of them; {where} is {value_type}, which "
                      f"numba counts or may count: handed back borrowed, it could be freed early")


def _without_owner(context, builder, value_type, value):
    """``value`` (LLVM) of ``value_type`` with the meminfo of every array in it null."""
    if isinstance(value_type, types.Array):
        array = context.make_array(value_type)(context, builder, value=value)
        array.meminfo = cgutils.get_null_value(array.meminfo.type)
        return array._getvalue()
    if isinstance(value_type, types.BaseTuple):
        for position, member in enumerate(value_type.types):
            stripped = _without_owner(context, builder, member, builder.extract_value(value, position))
            value = builder.insert_value(value, stripped, position)
        return value
    return value  # a number, a record, an enum member, ...: nothing counted


@intrinsic
def borrowed(typingctx, value):
    """``value`` (an array, or a tuple or namedtuple of arrays, numbers, records and such tuples) without owners.

    Same type, same data: only the reference counting is gone. See the module docstring for when
    this is safe (a function's own parameters, used only until it returns) and what it refuses.
    """
    _refuse_what_cannot_be_borrowed(value)

    def codegen(context, builder, signature, args):
        return _without_owner(context, builder, signature.args[0], args[0])

    return value(value), codegen
