"""Merge response grids: many runs or robots, one map, exactly where the maths allows.

Every method's state is a sufficient statistic that combines without the readings:

- Bayes keeps per-bin log-odds ``l = prior + sum of logit(v)`` (eq. 27 in log form), so ``k``
  maps merge as ``sum(l_i) - (k - 1) prior``;
- Dempster-Shafer keeps summed weights of evidence (Dempster's rule for simple support
  functions, eq. 18), so maps merge by adding ``w_response`` and ``w_no_response``;
- winner-take-all keeps the maximum evidence (eq. 23, 31), so maps merge by ``max``.

The optional layers follow: coverage bits are OR-ed, hit counts added (clipped to uint32),
``used``/``skipped`` summed. ``clipped`` is summed too, an upper bound: a cone clipped by one
shard may fit the union. A merge therefore equals the map built from all the readings,
whatever way they were split, up to float32 rounding (the tests demand 1e-5).

**Lattices.** Grids of the same resolution whose origins differ by whole cells share a
lattice and merge onto the union of their extents (or onto a given ``spec`` on the same
lattice, cropping). Any other placement needs a transform.

**Frames.** A map built in another frame merges through a known rigid transform
``source2target`` (:class:`Transform2D`): each target cell takes the values of the source
cell under its centre (nearest cell), and direction bins rotate with the frame (target bin
``b`` takes the source bin holding the direction ``centre(b) - yaw``). This is exact when
cells land on cells (``yaw`` a multiple of 90 degrees, a shift by whole cells) and ``yaw`` is
a multiple of ``360 / n``; :func:`is_exact` says which. Otherwise cells and directions are
resampled to the nearest, and the loss is measured in ``docs/beyond-the-paper.md``.

**Forgetting.** Grids with the same half-life merge exactly as well: each bin combines the
contributions decayed to the latest of their reference times (for additive evidence the
decay is linear, for ``max`` it is monotone), so the result equals the map of the whole log.
Grids with different half-lives, or with and without forgetting, are refused.

Examples
--------
>>> from respgrid.core.grid import GridSpec
>>> spec = GridSpec.from_bounds(0.0, 0.0, 4.0, 4.0, resolution=0.1)
>>> a = ResponseGrid(spec, directions=8)
>>> b = ResponseGrid(spec, directions=8)
>>> a.update(0.5, 2.0, 0.0, 2.0)
>>> b.update(0.5, 2.1, 0.1, 2.0)
>>> both = ResponseGrid(spec, directions=8)
>>> _ = both.update_many([0.5, 0.5], [2.0, 2.1], [0.0, 0.1], [2.0, 2.0])
>>> bool(np.allclose(merge(a, b).occupancy(), both.occupancy(), atol=1e-6))
True
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from respgrid.core.grid import GridSpec, bin_centres, direction_bin
from respgrid.errors import ConfigError
from respgrid.fusion import forgetting
from respgrid.mapping.mapper import ResponseGrid

__all__ = ["Transform2D", "is_exact", "merge", "transform_grid", "union_spec"]

_LATTICE_TOL = 1e-6  # in cells: origins this close to a whole number of cells share a lattice
_ANGLE_TOL = 1e-9  # radians


@dataclass(frozen=True, slots=True, kw_only=True)
class Transform2D:
    """A rigid 2-D transform ``source2target``: ``p_target = R(yaw) p_source + (x, y)``.

    Parameters
    ----------
    x, y : float
        Translation in metres (the source frame's origin in the target frame).
    yaw : float
        Rotation in radians, counter-clockwise.

    Examples
    --------
    >>> t = Transform2D(x=1.0, y=0.0, yaw=math.pi / 2)
    >>> [round(float(v), 12) for v in t.apply(1.0, 0.0)]
    [1.0, 1.0]
    >>> [round(float(v), 12) for v in t.inverse().apply(1.0, 1.0)]
    [1.0, 0.0]
    """

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0

    def __post_init__(self) -> None:
        for name in ("x", "y", "yaw"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise ConfigError(f"Transform2D: {name} must be a finite number (got {value!r})")
            object.__setattr__(self, name, float(value))

    @classmethod
    def from_degrees(cls, x: float, y: float, yaw_deg: float) -> Transform2D:
        """A transform with the rotation given in degrees."""
        return cls(x=x, y=y, yaw=math.radians(yaw_deg))

    def apply(self, x: ArrayLike, y: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Source points ``(x, y)`` (metres) in the target frame."""
        xs = np.asarray(x, dtype=np.float64)
        ys = np.asarray(y, dtype=np.float64)
        c, s = _cos_sin(self.yaw)
        return c * xs - s * ys + self.x, s * xs + c * ys + self.y

    def inverse(self) -> Transform2D:
        """``target2source``."""
        c, s = _cos_sin(self.yaw)
        return Transform2D(x=-(c * self.x + s * self.y), y=s * self.x - c * self.y, yaw=-self.yaw)

    @property
    def is_identity(self) -> bool:
        """No translation and no rotation."""
        return self.x == 0.0 and self.y == 0.0 and _quarter_turns(self.yaw) == 0


def _quarter_turns(yaw: float) -> int | None:
    """``k`` if ``yaw`` is ``k * 90`` degrees (mod 360, ``k`` in 0..3), else None."""
    q = yaw / (0.5 * math.pi)
    k = round(q)
    return k % 4 if abs(q - k) * 0.5 * math.pi < _ANGLE_TOL else None


def _cos_sin(yaw: float) -> tuple[float, float]:
    # Exact for quarter turns, so that cells on a lattice land exactly on cells.
    k = _quarter_turns(yaw)
    if k is not None:
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[k]
    return math.cos(yaw), math.sin(yaw)


def _offset_cells(spec: GridSpec, target: GridSpec) -> tuple[int, int] | None:
    """Whole-cell ``(rows, cols)`` offset of ``spec``'s cell (0, 0) in ``target``, if any."""
    if not math.isclose(spec.resolution, target.resolution, rel_tol=1e-12):
        return None
    dc = (spec.origin[0] - target.origin[0]) / target.resolution
    dr = (spec.origin[1] - target.origin[1]) / target.resolution
    if abs(dc - round(dc)) > _LATTICE_TOL or abs(dr - round(dr)) > _LATTICE_TOL:
        return None
    return round(dr), round(dc)


def union_spec(specs: Sequence[GridSpec]) -> GridSpec:
    """The smallest grid on the first spec's lattice that holds every one of ``specs``.

    Raises
    ------
    ConfigError
        The specs differ in resolution or are not on a shared lattice (origins a whole
        number of cells apart).

    Examples
    --------
    >>> a = GridSpec(resolution=0.5, shape=(2, 2))
    >>> b = GridSpec(resolution=0.5, shape=(2, 2), origin=(1.0, -0.5))
    >>> union_spec([a, b])
    GridSpec(resolution=0.5, shape=(3, 4), origin=(0.0, -0.5))
    """
    if not specs:
        raise ConfigError("union_spec: no grids given")
    base = specs[0]
    lows: list[tuple[int, int]] = []
    highs: list[tuple[int, int]] = []
    for i, spec in enumerate(specs):
        offset = _offset_cells(spec, base)
        if offset is None:
            raise ConfigError(
                f"grid {i} (origin {spec.origin}, {spec.resolution} m cells) is not on the lattice "
                f"of grid 0 (origin {base.origin}, {base.resolution} m cells): expected the same "
                "resolution and origins a whole number of cells apart; pass a transform to resample"
            )
        lows.append(offset)
        highs.append((offset[0] + spec.rows, offset[1] + spec.cols))
    r0 = min(lo[0] for lo in lows)
    c0 = min(lo[1] for lo in lows)
    r1 = max(hi[0] for hi in highs)
    c1 = max(hi[1] for hi in highs)
    res = base.resolution
    origin = (base.origin[0] + c0 * res, base.origin[1] + r0 * res)
    return GridSpec(resolution=res, shape=(r1 - r0, c1 - c0), origin=origin)


def is_exact(spec: GridSpec, directions: int, source2target: Transform2D, target: GridSpec) -> bool:
    """Whether :func:`transform_grid` moves a grid onto ``target`` without loss.

    True when ``yaw`` is a multiple of 90 degrees and of ``360 / directions`` and every
    source cell centre lands on a target cell centre (same resolution, shift by whole cells).

    Examples
    --------
    >>> spec = GridSpec(resolution=0.1, shape=(4, 4))
    >>> is_exact(spec, 8, Transform2D.from_degrees(0.3, -0.2, 90.0), spec)
    True
    >>> is_exact(spec, 8, Transform2D.from_degrees(0.0, 0.0, 45.0), spec)
    False
    >>> is_exact(spec, 3, Transform2D.from_degrees(0.0, 0.0, 90.0), spec)
    False
    """
    if _quarter_turns(source2target.yaw) is None:
        return False
    steps = source2target.yaw * directions / (2.0 * math.pi)
    if abs(steps - round(steps)) > _ANGLE_TOL * directions:
        return False
    if not math.isclose(spec.resolution, target.resolution, rel_tol=1e-12):
        return False
    x0, y0 = source2target.apply(*spec.to_world(0, 0))
    dc = (float(x0) - target.origin[0]) / target.resolution - 0.5
    dr = (float(y0) - target.origin[1]) / target.resolution - 0.5
    return abs(dc - round(dc)) <= _LATTICE_TOL and abs(dr - round(dr)) <= _LATTICE_TOL


def _fill_values(grid: ResponseGrid) -> dict[str, Any]:
    """The value of each state layer in a cell that nothing measured."""
    fills: dict[str, Any] = {name: 0.0 for name in grid.state_arrays()}
    fills.update(zip(grid.rule.stored, grid.rule.initial(grid.directions), strict=True))
    fills["t_last"] = -np.inf
    return fills


def _target_spec(grid: ResponseGrid, source2target: Transform2D, like: GridSpec) -> GridSpec:
    """The cells on ``like``'s lattice covering the transformed extent of ``grid``."""
    xmin, ymin, xmax, ymax = grid.spec.bounds
    xs, ys = source2target.apply([xmin, xmax, xmax, xmin], [ymin, ymin, ymax, ymax])
    res = like.resolution
    ox, oy = like.origin
    # Snap outward to the lattice; the slack keeps a corner on a lattice line from adding a cell.
    c0 = math.floor((float(xs.min()) - ox) / res + _LATTICE_TOL)
    c1 = math.ceil((float(xs.max()) - ox) / res - _LATTICE_TOL)
    r0 = math.floor((float(ys.min()) - oy) / res + _LATTICE_TOL)
    r1 = math.ceil((float(ys.max()) - oy) / res - _LATTICE_TOL)
    return GridSpec(
        resolution=res,
        shape=(max(r1 - r0, 1), max(c1 - c0, 1)),
        origin=(ox + c0 * res, oy + r0 * res),
    )


def transform_grid(
    grid: ResponseGrid, source2target: Transform2D, *, spec: GridSpec | None = None
) -> ResponseGrid:
    """``grid`` moved into another frame: cells resampled, direction bins rotated.

    Parameters
    ----------
    grid : ResponseGrid
        A map in the source frame.
    source2target : Transform2D
        Where the source frame lies in the target frame.
    spec : GridSpec, optional
        The target cells. Default: the cells on ``grid``'s own lattice, carried into the
        target frame, that cover the transformed extent (the transformed source cells
        themselves when :func:`is_exact` holds).

    Returns
    -------
    ResponseGrid
        A new grid in the target frame; cells no source cell lies under hold the prior.

    Examples
    --------
    >>> src = GridSpec(resolution=0.1, shape=(20, 30))
    >>> a = ResponseGrid(src, directions=4)
    >>> a.update(0.55, 1.05, 0.0, 2.0)  # looking along +x (bin 0), echo at (2.55, 1.05)
    >>> b = transform_grid(a, Transform2D.from_degrees(0.0, 0.0, 90.0))
    >>> b.spec.shape, b.spec.origin
    ((30, 20), (-2.0, 0.0))
    >>> row, col = b.spec.to_cell(-1.05, 2.55)  # the echo point, turned a quarter
    >>> int(np.argmax(b.responses()[:, row, col]))  # now seen along +y: bin 1
    1
    """
    if not isinstance(source2target, Transform2D):
        raise ConfigError(
            f"source2target must be a Transform2D (got {type(source2target).__name__})"
        )
    like = _lattice_in_target(grid.spec, source2target)
    target = _target_spec(grid, source2target, like) if spec is None else spec
    n = grid.directions
    # Target bin b takes the source bin holding the direction centre(b) - yaw.
    source_bin = direction_bin(bin_centres(n) - source2target.yaw, n)
    x, y = target.cell_centres()
    sx, sy = source2target.inverse().apply(x, y)
    rows, cols = grid.spec.to_cell(sx, sy)
    inside = grid.spec.contains(rows, cols)
    r_in, c_in = rows[inside], cols[inside]
    arrays = grid.state_arrays()
    fills = _fill_values(grid)
    out: dict[str, NDArray[Any]] = {}
    for name, src in arrays.items():
        if name == "hits":
            dst = np.zeros(target.shape, dtype=src.dtype)
            dst[inside] = src[r_in, c_in]
        elif name == "coverage_bits":
            bits = _unpack_bits(src, n)
            moved = np.zeros((n, *target.shape), dtype=bool)
            moved[:, inside] = bits[source_bin][:, r_in, c_in]
            dst = _pack_bits(moved)
        else:
            dst = np.full((n, *target.shape), fills[name], dtype=src.dtype)
            dst[:, inside] = src[source_bin][:, r_in, c_in]
        out[name] = dst
    moved_grid = ResponseGrid.from_layers(
        target, grid.sonar, grid.method, out, time=grid.time, half_life=grid.half_life
    )
    moved_grid.used, moved_grid.skipped, moved_grid.clipped = grid.used, grid.skipped, grid.clipped
    return moved_grid


def _lattice_in_target(spec: GridSpec, source2target: Transform2D) -> GridSpec:
    """A one-cell spec on the lattice whose cell centres include the transformed centre of
    source cell (0, 0): for quarter turns, the source lattice carried into the target frame."""
    xs, ys = source2target.apply(*spec.to_world(0, 0))
    res = spec.resolution
    return GridSpec(resolution=res, shape=(1, 1), origin=(float(xs) - res / 2, float(ys) - res / 2))


def _unpack_bits(packed: NDArray[np.uint8], n: int) -> NDArray[np.bool_]:
    bins = np.arange(n)
    shifted = packed[bins >> 3] >> (bins & 7)[:, None, None].astype(np.uint8)
    return np.asarray(shifted & 1, dtype=bool)


def _pack_bits(bits: NDArray[np.bool_]) -> NDArray[np.uint8]:
    n = bits.shape[0]
    out = np.zeros(((n + 7) // 8, *bits.shape[1:]), dtype=np.uint8)
    for b in range(n):
        out[b >> 3] |= bits[b].astype(np.uint8) << np.uint8(b & 7)
    return out


def _check_compatible(grids: Sequence[ResponseGrid]) -> None:
    first = grids[0]
    for i, g in enumerate(grids[1:], start=1):
        if not isinstance(g, ResponseGrid):
            raise ConfigError(f"merge: argument {i} is not a ResponseGrid ({type(g).__name__})")
        checks = (
            ("method", first.method.value, g.method.value),
            ("directions n", first.directions, g.directions),
            ("sensor model", first.sonar, g.sonar),
            ("half_life", first.half_life, g.half_life),
        )
        for what, want, got in checks:
            if want != got:
                raise ConfigError(
                    f"merge: grid {i} has {what} {got!r}, grid 0 has {want!r}; maps merge only "
                    "with the same method, n, sensor model and forgetting"
                )


def merge(
    *grids: ResponseGrid,
    transforms: Sequence[Transform2D | None] | None = None,
    spec: GridSpec | None = None,
) -> ResponseGrid:
    """Merge maps of the same method, ``n``, sensor model and forgetting into one.

    Parameters
    ----------
    *grids : ResponseGrid
        One or more maps. Without transforms they must share a lattice (same resolution,
        origins a whole number of cells apart).
    transforms : sequence of Transform2D or None, optional
        One per grid: ``source2target`` from that grid's frame into the frame of the result
        (``None``: already in it). Grids are first moved with :func:`transform_grid` onto
        the lattice of the first grid (or of ``spec``).
    spec : GridSpec, optional
        The cells of the result, on the grids' lattice; default the union of their extents.
        Cells of the inputs outside it are dropped.

    Returns
    -------
    ResponseGrid
        A new grid; its :attr:`~ResponseGrid.time` is the latest of the inputs'. It keeps
        the coverage and hit layers only if every input has them.

    Raises
    ------
    ConfigError
        No grids; mismatched method, ``n``, sensor model or half-life; grids (or ``spec``)
        not on a shared lattice; a transforms list of the wrong length.

    Examples
    --------
    Two robots' maps, robot b's frame a quarter turn from a's and 1 m along its x axis:

    >>> from respgrid.core.grid import GridSpec
    >>> spec = GridSpec.from_bounds(0.0, 0.0, 3.0, 2.0, resolution=0.1)
    >>> a = ResponseGrid(spec, method="winner-take-all", directions=8)
    >>> b = ResponseGrid(spec, method="winner-take-all", directions=8)
    >>> a.update(0.55, 1.05, 0.0, 1.0)
    >>> b.update(1.05, 0.55, math.pi / 2, 1.0)
    >>> both = merge(a, b, transforms=[None, Transform2D.from_degrees(1.0, 0.0, 90.0)])
    >>> both.spec.shape, both.used
    ((30, 40), 2)
    """
    if not grids:
        raise ConfigError("merge: no grids given")
    if not isinstance(grids[0], ResponseGrid):
        raise ConfigError(f"merge: argument 0 is not a ResponseGrid ({type(grids[0]).__name__})")
    _check_compatible(grids)
    if transforms is not None:
        if len(transforms) != len(grids):
            raise ConfigError(
                f"merge: got {len(transforms)} transforms for {len(grids)} grids "
                "(give one per grid, None for a grid already in the target frame)"
            )
        if spec is not None:
            lattice = spec
        elif transforms[0] is None:
            lattice = grids[0].spec
        else:
            lattice = _lattice_in_target(grids[0].spec, transforms[0])
        moved = []
        for g, t in zip(grids, transforms, strict=True):
            if t is None or (t.is_identity and _offset_cells(g.spec, lattice) is not None):
                moved.append(g)
            else:
                moved.append(transform_grid(g, t, spec=_target_spec(g, t, lattice)))
        grids = tuple(moved)
    if spec is None:
        return _combine(grids, union_spec([g.spec for g in grids]))
    for i, g in enumerate(grids):
        if _offset_cells(g.spec, spec) is None:
            raise ConfigError(
                f"merge: grid {i} (origin {g.spec.origin}, {g.spec.resolution} m cells) is not "
                f"on the lattice of spec (origin {spec.origin}, {spec.resolution} m cells): "
                "expected the same resolution and origins a whole number of cells apart"
            )
    return _combine(grids, spec)


def _combine(grids: Sequence[ResponseGrid], target: GridSpec) -> ResponseGrid:
    first = grids[0]
    n = first.directions
    half_life = first.half_life
    states = [g.state_arrays() for g in grids]
    rule = first.rule
    keep_cov = all(g.has_coverage for g in grids)
    keep_hits = all(g.has_hits for g in grids)
    shape = (n, *target.shape)
    windows = []
    for g in grids:
        offset = _offset_cells(g.spec, target)
        assert offset is not None  # checked by union_spec
        windows.append(_window(g.spec, offset, target))
    t_ref = np.full(shape, -np.inf)
    if half_life is not None:
        for state, (dst, src) in zip(states, windows, strict=True):
            np.maximum(
                t_ref[(slice(None), *dst)],
                state["t_last"][(slice(None), *src)],
                out=t_ref[(slice(None), *dst)],
            )
    out: dict[str, NDArray[Any]] = {}
    # Each layer combines its grids' contributions above the initial value (the rule's
    # merge: addition of evidence, or max for winner-take-all), then adds it back.
    for name, base in zip(rule.stored, rule.initial(n), strict=True):
        acc = rule.merge_start(shape)
        for state, (dst, src) in zip(states, windows, strict=True):
            part = state[name][(slice(None), *src)].astype(np.float64) - base
            if half_life is not None:
                # Each contribution decayed from its reference time to the merged one.
                t_src = state["t_last"][(slice(None), *src)]
                age = np.full(t_src.shape, np.inf)
                np.subtract(t_ref[(slice(None), *dst)], t_src, out=age, where=np.isfinite(t_src))
                part = part * forgetting.decay_factor(age, half_life)
            rule.merge_into(acc[(slice(None), *dst)], part)
        out[name] = (rule.merge_end(acc) + base).astype(np.float32)
    if keep_cov:
        cov = np.zeros(((n + 7) // 8, *target.shape), dtype=np.uint8)
        for state, (dst, src) in zip(states, windows, strict=True):
            cov[(slice(None), *dst)] |= state["coverage_bits"][(slice(None), *src)]
        out["coverage_bits"] = cov
    if keep_hits:
        hits = np.zeros(target.shape, dtype=np.uint64)
        for state, (dst, src) in zip(states, windows, strict=True):
            hits[dst] += state["hits"][src]
        out["hits"] = np.minimum(hits, np.iinfo(np.uint32).max).astype(np.uint32)
    if half_life is not None:
        out["t_last"] = t_ref
    times = [g.time for g in grids if g.time is not None]
    merged = ResponseGrid.from_layers(
        target,
        first.sonar,
        first.method,
        out,
        time=max(times) if times else None,
        half_life=half_life,
    )
    merged.used = sum(g.used for g in grids)
    merged.skipped = sum(g.skipped for g in grids)
    merged.clipped = sum(g.clipped for g in grids)
    return merged


def _window(
    spec: GridSpec, offset: tuple[int, int], target: GridSpec
) -> tuple[tuple[slice, slice], tuple[slice, slice]]:
    """Matching (target, source) row and column slices of a grid placed at ``offset``."""
    dr, dc = offset
    r0, c0 = max(dr, 0), max(dc, 0)
    r1, c1 = min(dr + spec.rows, target.rows), min(dc + spec.cols, target.cols)
    if r1 <= r0 or c1 <= c0:
        empty = (slice(0, 0), slice(0, 0))
        return empty, empty
    return (slice(r0, r1), slice(c0, c1)), (slice(r0 - dr, r1 - dr), slice(c0 - dc, c1 - dc))
