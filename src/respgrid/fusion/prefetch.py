"""A software prefetch of one array element's cache line, for numba code.

Forgetting's row loops (:mod:`respgrid.fusion.decay_rows`) read and write 20 bytes per bin
(float32 value, float64 ``t_last`` and time scale) against the plain kernels' 4, and a map's
rows touched in random order miss the core's L2. :func:`prefetch` asks the core to fetch a
line before the loop needs it (LLVM's ``llvm.prefetch``, as a write with high locality),
so the misses of a cone's rows overlap instead of following one another. It never faults
and changes no value.
"""

from __future__ import annotations

from typing import Any

from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

__all__ = ["prefetch"]


def _prefetch_typer(typingctx: Any, array: Any, index: Any) -> Any:
    """``prefetch(array, index)``: the line of ``array.flat[index]`` (a 1-d array, an
    unsigned or signed integer index, not checked against the bounds)."""
    if not (isinstance(array, types.Array) and isinstance(index, types.Integer)):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        byte = ir.IntType(8).as_pointer()
        pointer = builder.bitcast(builder.gep(data, [args[1]]), byte)
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [byte, i32, i32, i32])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.prefetch.p0")  # type: ignore[no-untyped-call]
        # rw = 1 (for a write), locality = 3 (keep in all levels), cache = 1 (data)
        builder.call(fn, [pointer, i32(1), i32(3), i32(1)])
        return context.get_dummy_value()

    return types.void(array, index), codegen


# Typed as Any: numba's intrinsic wrapper declares the typing function's arguments.
prefetch: Any = intrinsic(_prefetch_typer)
