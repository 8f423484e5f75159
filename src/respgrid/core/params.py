"""The reading-parameter row: what the update kernels know of one reading, named once.

A batch reaches the kernels (:mod:`respgrid.fusion.kernels`, :mod:`respgrid.fusion.forgetting`)
as a C-contiguous float64 array, one row per reading, columns :data:`PARAM_COLUMNS` (and
:data:`T`, the reading's time, with forgetting). Every writer and reader indexes the columns by
the names below; numba reads module-level integers as compile-time constants, so a name costs
nothing over a number.

Columns (metres, radians, map frame):

- ``X``, ``Y``: the sensor; ``THETA``: the beam axis; ``HALF``: half the beam width;
- ``RMIN``: cells nearer than this are not updated; ``R_FRONT``: cells nearer are in front
  (``<=`` when ``FRONT_INCLUSIVE`` is 1.0, a no-echo reading); ``R_OUTER``: the cone's
  outer radius;
- ``BIN``: the reading's direction bin (:func:`respgrid.core.grid.direction_bin`), a whole
  number;
- ``D_FRONT``, ``D_ARC``: the fusion rule's deltas for front and arc cells;
- ``COS_A``, ``SIN_A``, ``COS_B``, ``SIN_B``: cos and sin of the edge directions
  ``a = theta + half`` and ``b = theta - half``, computed once per reading.

A sonar model's constants, resolved for one grid, travel to the packing kernel as rows of
:data:`MODEL_COLUMNS` (indices ``M_...``).
"""

from __future__ import annotations

__all__ = [
    "BIN",
    "COS_A",
    "COS_B",
    "D_ARC",
    "D_FRONT",
    "FORGETTING_COLUMNS",
    "FRONT_INCLUSIVE",
    "HALF",
    "MODEL_COLUMNS",
    "M_COS_HALF",
    "M_D_FRONT",
    "M_HALF",
    "M_IGNORE_NO_ECHO",
    "M_RMAX",
    "M_RMIN",
    "M_SIN_HALF",
    "M_TOL",
    "PARAM_COLUMNS",
    "RMIN",
    "R_FRONT",
    "R_OUTER",
    "SIN_A",
    "SIN_B",
    "THETA",
    "T",
    "X",
    "Y",
]

X, Y, THETA, HALF, RMIN, R_FRONT, R_OUTER, FRONT_INCLUSIVE = range(8)
BIN, D_FRONT, D_ARC, COS_A, SIN_A, COS_B, SIN_B = range(8, 15)
PARAM_COLUMNS = (
    "x",
    "y",
    "theta",
    "half",
    "rmin",
    "r_front",
    "r_outer",
    "front_inclusive",
    "bin",
    "d_front",
    "d_arc",
    "cos_a",
    "sin_a",
    "cos_b",
    "sin_b",
)
# Forgetting's rows: the columns above, then the reading's log time in seconds.
T = len(PARAM_COLUMNS)
FORGETTING_COLUMNS = (*PARAM_COLUMNS, "t")

M_HALF, M_RMIN, M_RMAX, M_TOL, M_D_FRONT, M_IGNORE_NO_ECHO, M_COS_HALF, M_SIN_HALF = range(8)
MODEL_COLUMNS = (
    "half",
    "rmin",
    "rmax",
    "tol",
    "d_front",
    "ignore_no_echo",
    "cos_half",
    "sin_half",
)
