"""A float32's bits as a uint32 and back, for numba code: one LLVM ``bitcast`` each.

Winner-take-all's row loops store ``max`` of a cell's value and its evidence, the old value
where a lane is masked. Written as a select of the loaded value, LLVM's code generator turns
that store into a masked store (``vmovups ... {k}``): on the AMD EPYC host the method ran
at 0.43-0.64x Bayes with it, at 0.63-0.69x with a full store, in the same runs (load 4-5;
docs/performance.md, "Masked stores"). OR-ing the selected value's bits with a word that is
zero at run time, but that the compiler cannot see is zero, keeps the store a full one, and
leaves every bit as it was (NaN payloads and signed zeros included). A bitcast vectorises;
it is not a call.
"""

from __future__ import annotations

from typing import Any

from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

__all__ = ["as_bits", "from_bits"]


def _as_bits_typer(typingctx: Any, value: Any) -> Any:
    """``as_bits(x)``: the float32 ``x``'s bits, as a uint32."""
    if value != types.float32:
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.bitcast(args[0], ir.IntType(32))

    return types.uint32(value), codegen


def _from_bits_typer(typingctx: Any, value: Any) -> Any:
    """``from_bits(u)``: the float32 whose bits are the uint32 ``u``."""
    if value != types.uint32:
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.bitcast(args[0], ir.FloatType())

    return types.float32(value), codegen


# Typed as Any: numba's intrinsic wrapper declares the typing function's arguments.
as_bits: Any = intrinsic(_as_bits_typer)
from_bits: Any = intrinsic(_from_bits_typer)
