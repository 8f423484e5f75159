"""Grid geometry and the conventions every module of respgrid follows.

Conventions (written once, kept everywhere)
-------------------------------------------
- Units are SI inside the package: metres, radians, seconds. Other units appear only at
  the edges (file readers, command-line options) under explicit names such as
  ``--beam-width-deg``.
- World points are ``(x, y)`` in the map frame; angles are measured counter-clockwise
  from the map's x axis.
- Arrays are indexed ``[row, col]``. Row 0 is the *lowest* y (the order of a ROS
  ``nav_msgs/OccupancyGrid``); column 0 is the lowest x. Rows are flipped only when an
  image is written.
- Per-direction state is shaped ``(directions, rows, cols)``.
- Cell ``(row, col)`` covers ``[ox + col*res, ox + (col+1)*res) x [oy + row*res, oy + (row+1)*res)``
  where ``(ox, oy)`` is :attr:`GridSpec.origin`, the outer corner of cell ``(0, 0)``.
  Its centre is at ``(ox + (col + 0.5) * res, oy + (row + 0.5) * res)``.
- Direction bins are fixed in the map frame: bin ``k`` of ``n`` holds the directions
  ``[k * 2pi/n, (k + 1) * 2pi/n)``. :func:`direction_bin` is the one function that maps an
  angle to its bin; :func:`bin_centres` gives each bin's central angle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, overload

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from respgrid.errors import ConfigError

__all__ = ["GridSpec", "bin_centres", "bin_of", "direction_bin", "wrap_angle"]

TWO_PI = 2.0 * math.pi
# A rotating head's 7.5 degree steps land exactly on bin edges (7.5 * k = 360 / n * j);
# without this nudge, rounding in theta * n / 2pi would put some of them one bin low.
BIN_EPSILON = 1e-9


def wrap_angle(theta: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles to ``[0, 2pi)``, in float64.

    Examples
    --------
    >>> float(wrap_angle(-math.pi / 2))
    4.71238898038469
    """
    wrapped = np.mod(np.asarray(theta, dtype=np.float64), TWO_PI)
    # np.mod can return exactly 2pi for tiny negative inputs; fold it back to 0.
    return np.where(wrapped >= TWO_PI, 0.0, wrapped)


def _bin_of(theta: float, directions: int) -> int:
    # The one formula, in float64 (see direction_bin). Python runs this source for a scalar,
    # numba compiles it for the kernels and for arrays (bin_of). Python's float % and
    # numba's are np.mod's floor modulo; wrapping can give exactly 2pi for a tiny negative
    # angle, folded back to 0.
    if not math.isfinite(theta):
        return 0
    w = theta % TWO_PI
    w = 0.0 if w >= TWO_PI else w
    return math.floor(w * (directions / TWO_PI) + BIN_EPSILON) % directions


bin_of = numba.njit(cache=True, inline="always")(_bin_of)


@numba.njit(cache=True)
def _bins(theta: NDArray[np.float64], directions: int) -> NDArray[np.int64]:
    out = np.empty(theta.shape[0], dtype=np.int64)
    for i in range(theta.shape[0]):
        out[i] = bin_of(theta[i], directions)
    return out


@overload
def direction_bin(theta: float, directions: int) -> int: ...
@overload
def direction_bin(theta: NDArray[Any], directions: int) -> NDArray[np.int64]: ...
def direction_bin(theta: float | NDArray[Any], directions: int) -> int | NDArray[np.int64]:
    """Map beam directions (rad, map frame, any value) to their direction bin.

    Bin ``k`` of ``n`` holds ``[k * 2pi/n, (k + 1) * 2pi/n)``, counter-clockwise from the
    map's x axis. Computed in float64 as ``floor(wrap(theta) * n / 2pi + 1e-9) mod n``;
    the ``1e-9`` puts an angle that lies on a bin edge up to rounding into the upper bin.
    A non-finite angle gives bin 0. The kernels compute the same formula (:data:`bin_of`,
    the same source compiled by numba).

    Parameters
    ----------
    theta : float or array
        Beam axis direction in radians, map frame.
    directions : int
        Number of bins ``n >= 1``.

    Returns
    -------
    int or ndarray of int64
        The bin index in ``[0, n)``, a Python int for a scalar input.

    Examples
    --------
    >>> direction_bin(math.radians(45.0), 8)
    1
    >>> direction_bin(-1e-12, 8)
    0
    """
    if directions < 1:
        raise ConfigError(f"directions must be >= 1 (got {directions})")
    if isinstance(theta, float):
        return _bin_of(theta, directions)
    angles = np.asarray(theta, dtype=np.float64)
    bins = _bins(np.ascontiguousarray(angles.reshape(-1)), directions).reshape(angles.shape)
    if angles.ndim == 0:
        return int(bins)
    return bins


def bin_centres(directions: int) -> NDArray[np.float64]:
    """Central angle (rad, map frame) of each of the ``directions`` bins, shape ``(n,)``.

    Examples
    --------
    >>> np.degrees(bin_centres(4)).tolist()
    [45.0, 135.0, 225.0, 315.0]
    """
    if directions < 1:
        raise ConfigError(f"directions must be >= 1 (got {directions})")
    return (np.arange(directions, dtype=np.float64) + 0.5) * (TWO_PI / directions)


# The most cells along one side of a grid: beyond it cell indices are no longer exact in float64.
_MAX_SIDE = float(2**53)


@dataclass(frozen=True, slots=True, kw_only=True)
class GridSpec:
    """A regular 2-D grid: cell size, shape and where it lies in the map frame.

    Parameters
    ----------
    resolution : float
        Cell side in metres, > 0.
    shape : tuple of int
        ``(rows, cols)``, each >= 1.
    origin : tuple of float
        World ``(x, y)`` of the outer corner of cell ``(0, 0)`` (its lowest x and y).

    Examples
    --------
    >>> spec = GridSpec.from_bounds(0.0, 0.0, 1.0, 0.5, resolution=0.1)
    >>> spec.shape
    (5, 10)
    >>> spec.to_cell(0.25, 0.05)
    (0, 2)
    >>> spec.to_world(0, 2)
    (0.25, 0.05)
    """

    resolution: float
    shape: tuple[int, int]
    origin: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.resolution) and self.resolution > 0.0):
            raise ConfigError(f"resolution must be a finite length > 0 m (got {self.resolution})")
        if len(self.shape) != 2 or any(int(v) != v or v < 1 for v in self.shape):
            raise ConfigError(f"shape must be (rows, cols) with each >= 1 (got {self.shape})")
        if len(self.origin) != 2 or not all(math.isfinite(v) for v in self.origin):
            raise ConfigError(f"origin must be a finite (x, y) in metres (got {self.origin})")
        object.__setattr__(self, "resolution", float(self.resolution))
        object.__setattr__(self, "shape", (int(self.shape[0]), int(self.shape[1])))
        object.__setattr__(self, "origin", (float(self.origin[0]), float(self.origin[1])))

    @classmethod
    def from_bounds(
        cls, xmin: float, ymin: float, xmax: float, ymax: float, *, resolution: float
    ) -> GridSpec:
        """The grid with its origin at ``(xmin, ymin)`` that covers the bounds.

        Each axis gets ``ceil(extent / resolution - 1e-9)`` cells (at least one), so a
        bound that is a whole number of cells away does not add an empty cell.
        """
        values = (xmin, ymin, xmax, ymax)
        if not all(math.isfinite(v) for v in values):
            raise ConfigError(f"bounds must be finite (got {values})")
        if xmax <= xmin or ymax <= ymin:
            raise ConfigError(
                f"bounds must have xmax > xmin and ymax > ymin (got x {xmin}..{xmax}, "
                f"y {ymin}..{ymax})"
            )
        if not (math.isfinite(resolution) and resolution > 0.0):
            raise ConfigError(f"resolution must be a finite length > 0 m (got {resolution})")
        fcols, frows = (xmax - xmin) / resolution, (ymax - ymin) / resolution
        if not (fcols < _MAX_SIDE and frows < _MAX_SIDE):  # inf or beyond exact integers
            raise ConfigError(
                f"bounds x {xmin:g}..{xmax:g}, y {ymin:g}..{ymax:g} m at {resolution:g} m cells "
                f"are {frows:.3g} x {fcols:.3g} cells, beyond any grid; use coarser cells or "
                "smaller bounds"
            )
        cols = max(1, math.ceil(fcols - 1e-9))
        rows = max(1, math.ceil(frows - 1e-9))
        return cls(resolution=resolution, shape=(rows, cols), origin=(xmin, ymin))

    @property
    def rows(self) -> int:
        """Number of rows (along y)."""
        return self.shape[0]

    @property
    def cols(self) -> int:
        """Number of columns (along x)."""
        return self.shape[1]

    @property
    def size(self) -> int:
        """Number of cells."""
        return self.shape[0] * self.shape[1]

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the area the cells cover, metres."""
        ox, oy = self.origin
        return (ox, oy, ox + self.cols * self.resolution, oy + self.rows * self.resolution)

    @overload
    def to_cell(self, x: float, y: float) -> tuple[int, int]: ...
    @overload
    def to_cell(
        self, x: NDArray[Any], y: NDArray[Any]
    ) -> tuple[NDArray[np.int64], NDArray[np.int64]]: ...
    def to_cell(self, x: Any, y: Any) -> Any:
        """The ``(row, col)`` of the cell holding world point ``(x, y)``.

        Floors; a point outside the grid gives indices outside it, as they are (use
        :meth:`contains`). Scalars give ints, arrays give int64 arrays.
        """
        ox, oy = self.origin
        col = np.floor((np.asarray(x, dtype=np.float64) - ox) / self.resolution)
        row = np.floor((np.asarray(y, dtype=np.float64) - oy) / self.resolution)
        if np.ndim(col) == 0 and np.ndim(row) == 0:
            return int(row), int(col)
        return row.astype(np.int64), col.astype(np.int64)

    @overload
    def to_world(self, row: int, col: int) -> tuple[float, float]: ...
    @overload
    def to_world(
        self, row: NDArray[Any], col: NDArray[Any]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...
    def to_world(self, row: Any, col: Any) -> Any:
        """World ``(x, y)`` of the centre of cell ``(row, col)``; scalars or arrays."""
        ox, oy = self.origin
        x = ox + (np.asarray(col, dtype=np.float64) + 0.5) * self.resolution
        y = oy + (np.asarray(row, dtype=np.float64) + 0.5) * self.resolution
        if np.ndim(x) == 0 and np.ndim(y) == 0:
            return float(x), float(y)
        return x, y

    def contains(self, row: Any, col: Any) -> Any:
        """Whether ``(row, col)`` is a cell of this grid (bool, or a bool array)."""
        r = np.asarray(row)
        c = np.asarray(col)
        inside = (r >= 0) & (r < self.rows) & (c >= 0) & (c < self.cols)
        return bool(inside) if inside.ndim == 0 else inside

    def cell_centres(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(x, y)`` of every cell centre, each shaped ``(rows, cols)``."""
        rows, cols = np.indices(self.shape)
        x, y = self.to_world(rows, cols)
        return x, y

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description (inverse of :meth:`from_dict`)."""
        return {
            "resolution": self.resolution,
            "shape": list(self.shape),
            "origin": list(self.origin),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GridSpec:
        """Rebuild a spec written by :meth:`to_dict`."""
        try:
            shape = data["shape"]
            origin = data["origin"]
            return cls(
                resolution=float(data["resolution"]),
                shape=(int(shape[0]), int(shape[1])),
                origin=(float(origin[0]), float(origin[1])),
            )
        except (KeyError, TypeError, IndexError, ValueError) as exc:
            raise ConfigError(f"invalid grid description {data!r}: {exc}") from None
