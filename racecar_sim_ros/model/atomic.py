"""An atomic counter for compiled loops on numba's threads: :func:`fetch_add`.

numba has atomic operations for CUDA only. The lockstep laps (model/laplanes.py) share the batch's
next row between their threads through one int64 counter: a thread whose lane finishes a lap takes
the next row, so a thread on a busier core takes fewer laps instead of holding the batch up (with
a fixed half of the rows each, the batch waited for the slower thread).
"""
from __future__ import annotations

from numba import types
from numba.extending import intrinsic


@intrinsic
def fetch_add(typingctx, counter, value):
    """counter[0] += value, atomically (sequentially consistent); returns counter[0] before it.
    counter: a contiguous int64 array."""
    if not (isinstance(counter, types.Array) and counter.dtype == types.int64 and isinstance(value, types.Integer)):
        return None
    sig = types.int64(counter, types.int64)

    def codegen(context, builder, sig, args):
        ary = context.make_array(sig.args[0])(context, builder, args[0])
        return builder.atomic_rmw("add", ary.data, args[1], "seq_cst")
    return sig, codegen
