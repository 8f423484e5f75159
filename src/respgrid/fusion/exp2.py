"""``2 ** x`` in float64 as the C library computes it, in code the compiler vectorises.

Forgetting (:mod:`respgrid.fusion.forgetting`) decays every touched bin by
``2 ** (-age / half_life)``. Numba compiles ``2.0 ** x`` to a call of the C library's
``exp2``, one cell at a time, which kept the forgetting kernel's row loop scalar (9x the
plain kernel per reading, issue 17). :func:`exp2` is the algorithm of glibc's ``exp2``
(glibc 2.28 and later, ``sysdeps/ieee754/dbl-64/e_exp2.c``, from Arm's optimized-routines):
``x = k / N + r`` with ``N = 128`` and ``|r| <= 1 / (2 N)``, ``2 ** (k / N)`` from a table
and ``2 ** r`` from a degree-5 polynomial, evaluated in glibc's order with separate
multiplies and adds (x86-64 glibc builds ``exp2`` without fused multiply-adds, and numba
does not fuse them unless asked). It is written with array lookups and bit casts only, no
branch, so a loop over cells becomes vector instructions (a gather for the table).

On glibc it returns the library's ``exp2`` bit for bit on its domain ``|x| <= 928``
(``tests/fusion/test_exp2.py`` checks millions of arguments against ``math.exp2``); on other
C libraries it is within glibc's error bound, 0.52 ulp of the exact value, while theirs is
usually within 1 ulp. Outside the domain glibc switches to a scaled path for subnormal and
overflowing results; callers take ``2.0 ** x`` there (below :data:`EXP2_MIN`).
"""

from __future__ import annotations

from decimal import Decimal, localcontext
from typing import Any

import numba
import numpy as np
from numba.core import types
from numba.extending import intrinsic
from numpy.typing import NDArray

__all__ = ["EXP2_MIN", "EXP2_TABLE_BITS", "exp2", "exp2_table"]

EXP2_TABLE_BITS = 7
_N = 1 << EXP2_TABLE_BITS
# Below this (and above -EXP2_MIN) glibc takes its scaled path: call the library there.
EXP2_MIN = -928.0
# glibc's exp2_shift (0x1.8p52 / N): x + shift rounds x to a multiple of 1 / N.
_SHIFT = float.fromhex("0x1.8p45")
# glibc's exp2_poly: 2 ** r - 1 for |r| <= 1 / (2 N), abs error 1.2195 * 2 ** -65.
_C1 = float.fromhex("0x1.62e42fefa39efp-1")
_C2 = float.fromhex("0x1.ebfbdff82c424p-3")
_C3 = float.fromhex("0x1.c6b08d70cf4b5p-5")
_C4 = float.fromhex("0x1.3b2abd24650ccp-7")
_C5 = float.fromhex("0x1.5d7e09b4e3a84p-10")
# |x| < 2 ** -54: glibc returns 1.0 + x.
_TINY = float.fromhex("0x1p-54")


def exp2_table() -> tuple[NDArray[np.float64], NDArray[np.uint64]]:
    """glibc's ``__exp_data.tab``, computed: ``2 ** (i / N) ~= H[i] * (1 + T[i])``.

    Returns ``T`` (the relative tail, float64) and the bits of ``H[i]`` less ``i << 45``
    (uint64), for ``i`` in ``0 .. N - 1``: ``H[i]`` is ``2 ** (i / N)`` rounded to float64
    and ``T[i]`` the rounded ``(2 ** (i / N) - H[i]) / H[i]``, both from 60 digits, which
    gives glibc's table bit for bit (checked against the library on the development host).

    Examples
    --------
    >>> tail, top = exp2_table()
    >>> float(tail[0]), int(top[0]) == int(np.float64(1.0).view(np.uint64))
    (0.0, True)
    """
    tail = np.empty(_N, dtype=np.float64)
    top = np.empty(_N, dtype=np.uint64)
    with localcontext() as ctx:
        ctx.prec = 60
        for i in range(_N):
            exact = Decimal(2) ** (Decimal(i) / _N)
            high = float(exact)
            tail[i] = float((exact - Decimal(high)) / Decimal(high))
            bits = int(np.float64(high).view(np.uint64))
            top[i] = (bits - (i << (52 - EXP2_TABLE_BITS))) % (1 << 64)
    return tail, top


_TAIL, _TOP = exp2_table()


def _bits_of_typer(typingctx: Any, x: Any) -> Any:
    """The bits of a float64 as a uint64 (an LLVM bitcast, which vectorises)."""
    if x != types.float64:
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.bitcast(args[0], context.get_value_type(types.uint64))

    return types.uint64(types.float64), codegen


def _float_of_typer(typingctx: Any, u: Any) -> Any:
    """The float64 whose bits are a uint64."""
    if u != types.uint64:
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.bitcast(args[0], context.get_value_type(types.float64))

    return types.float64(types.uint64), codegen


# Typed as Any: numba's intrinsic wrapper declares the typing function's arguments.
_bits_of: Any = intrinsic(_bits_of_typer)
_float_of: Any = intrinsic(_float_of_typer)


@numba.njit(cache=True, inline="always", error_model="numpy")
def exp2(x: float) -> float:
    """``2 ** x`` for ``|x| <= 928`` (glibc's result bit for bit; see the module's notes).

    Outside that domain the result means nothing: callers test ``x >= EXP2_MIN``. No
    branch, so loops that call it vectorise.

    Examples
    --------
    >>> exp2(-1.0), exp2(-3.0), exp2(0.5) == 2.0**0.5
    (0.5, 0.125, True)
    """
    kd = x + _SHIFT
    ki = _bits_of(kd)  # k, in the low bits
    kd -= _SHIFT  # k / N
    r = x - kd
    i = ki & np.uint64(_N - 1)
    top = ki << np.uint64(52 - EXP2_TABLE_BITS)
    tail = _TAIL[i]
    sbits = _TOP[i] + top  # 2 ** (k / N) ~= scale * (1 + tail)
    r2 = r * r
    tmp = tail + r * _C1 + r2 * (_C2 + r * _C3) + r2 * r2 * (_C4 + r * _C5)
    scale = _float_of(sbits)
    y = scale + scale * tmp
    return 1.0 + x if abs(x) < _TINY else y
