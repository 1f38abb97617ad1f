"""Borrowed arrays: a view of an array (or of every array in a tuple) that does not hold a
reference to its memory.

Numba counts references to an array's memory with atomic increments and decrements: every array
argument of a compiled function that is not inlined, every view (``Q[l]``) and every tuple of
arrays costs a pair. In the lockstep laps' per-lane loop, where each lane's step passes its
parameter vector, driver state and track arrays through the driver's functions, these pairs were
~24 % of the batch's time (perf; a locked instruction also waits for the stores before it), and
~11 % of a single lap's. A borrowed array has no reference count (its meminfo is NULL, which
numba's NRT_incref/NRT_decref skip), and neither have its views.

The rule that keeps it safe: the owner outlives every borrowed view. Borrow arrays for the
duration of one call (``work(borrowed(a), ...)`` with ``a`` a local of the caller: numba releases
``a`` after its last use, the call) and never return or store a borrowed array.
"""
from __future__ import annotations

from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


def _borrow_value(context, builder, ty, value):
    if isinstance(ty, types.Array):
        ary = context.make_array(ty)(context, builder, value)
        ary.meminfo = cgutils.get_null_value(ary.meminfo.type)
        ary.parent = cgutils.get_null_value(ary.parent.type)
        return ary._getvalue()
    if isinstance(ty, types.BaseTuple):
        items = [_borrow_value(context, builder, t, builder.extract_value(value, k)) for k, t in enumerate(ty)]
        return context.make_tuple(builder, ty, items)
    return value


@intrinsic
def borrowed(typingctx, a):
    """``a`` (an array, or a tuple of arrays and scalars) without its reference counts."""
    def codegen(context, builder, sig, args):
        return _borrow_value(context, builder, sig.args[0], args[0])
    return a(a), codegen
