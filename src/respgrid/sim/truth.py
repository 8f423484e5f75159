"""Ground truth of a simulated run on a grid: what is there, what was seen, what hid.

- ``occupied``: cells a surface (wall, box side, pole) passes through; ``interior``: cells
  inside solid obstacles. A sonar map can only ever find ``occupied`` cells.
- ``seen``: cells some reading's cone (the rig's ``beam_width``, up to its range limit)
  reached with an unobstructed line of sight; ``hit`` the occupied ones among them, where a
  cone ray first met a surface.
- ``specular_hard``: hit cells that no ray met within the critical angle, i.e. where a smooth
  surface would answer (its level at that incidence and range over the threshold, as in
  :mod:`respgrid.sim.physics`); the surfaces a mapper can be expected to miss.

Each reading is sampled by rays across its cone, spaced half a cell apart at the range limit.
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import numba
import numpy as np
from numpy.typing import NDArray

from respgrid.core.atomic import atomic_write_bytes
from respgrid.core.grid import GridSpec
from respgrid.core.memory import require_memory
from respgrid.errors import MapFormatError
from respgrid.io.readings import Readings
from respgrid.io.rigs import Rig
from respgrid.sim.geometry import (
    CORNER,
    POLE,
    HashIndex,
    Points,
    SpatialHash,
    Walls,
    point_in_polygon,
)
from respgrid.sim.physics import P_DIFFUSE, P_K, EchoModel
from respgrid.sim.rays import Reach, beam, coherent, cross_seg, gather, level
from respgrid.sim.world import World

__all__ = ["RunLike", "Truth", "default_spec", "ground_truth", "occupied_cells"]

TRUTH_FORMAT = "respgrid-sim-truth"
TRUTH_VERSION = 1
_MAX_RAYS = 256
_NO_HIT, _HIT_WALL, _HIT_POLE = -1, 0, 1  # what a cone ray met first


class RunLike(Protocol):
    """What :func:`ground_truth` reads of a run: a :class:`respgrid.sim.simulate.SimRun`.

    (A protocol, so that this module does not import the one above it that calls it.)
    """

    @property
    def echo(self) -> EchoModel: ...
    @property
    def rig(self) -> Rig: ...
    @property
    def true_readings(self) -> Readings: ...
    @property
    def sensor_index(self) -> NDArray[np.int64]: ...
    @property
    def robot_true(self) -> NDArray[np.float64]: ...
    @property
    def robot_odom(self) -> NDArray[np.float64]: ...


class Cones(NamedTuple):
    """The readings' cones ``(N,)``: apex ``(sx, sy)``, axis ``theta``, ``half`` width (rad)
    and range limit ``rmax`` (m)."""

    sx: NDArray[np.float64]
    sy: NDArray[np.float64]
    theta: NDArray[np.float64]
    half: NDArray[np.float64]
    rmax: NDArray[np.float64]


class Marks(NamedTuple):
    """The truth grid (lower-left corner ``(gox, goy)``, cells of ``res`` metres, ``rows`` by
    ``cols``) and what the cones mark: cells ``seen``, ``hit`` and that would ``answer``, and
    per wall and point target whether it was hit and would answer."""

    gox: float
    goy: float
    res: float
    rows: int
    cols: int
    seen: NDArray[np.bool_]
    hit: NDArray[np.bool_]
    answer: NDArray[np.bool_]
    seg_hit: NDArray[np.bool_]
    seg_answer: NDArray[np.bool_]
    pt_hit: NDArray[np.bool_]
    pt_answer: NDArray[np.bool_]


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Truth:
    """Ground truth arrays (all ``(rows, cols)`` bool, row 0 = lowest y) and true poses.

    ``robot_true`` and ``robot_odom`` are ``(N, 3)`` robot poses per reading,
    ``sensor_true`` ``(N, 3)`` true sensor poses ``(x, y, theta)``. ``surface_names`` lists the
    world's shapes; ``surface_seen`` and ``surface_specular_hard`` flag, per shape, whether any
    of it was hit and whether it was hit only beyond the critical angle.
    """

    spec: GridSpec
    occupied: NDArray[np.bool_]
    interior: NDArray[np.bool_]
    seen: NDArray[np.bool_]
    hit: NDArray[np.bool_]
    specular_hard: NDArray[np.bool_]
    robot_true: NDArray[np.float64]
    robot_odom: NDArray[np.float64]
    sensor_true: NDArray[np.float64]
    surface_names: tuple[str, ...]
    surface_seen: NDArray[np.bool_]
    surface_specular_hard: NDArray[np.bool_]

    _ARRAYS = (
        "occupied",
        "interior",
        "seen",
        "hit",
        "specular_hard",
        "robot_true",
        "robot_odom",
        "sensor_true",
        "surface_seen",
        "surface_specular_hard",
    )

    def save(self, path: str | Path, *, overwrite: bool = False) -> Path:
        """Write a ``.npz`` (atomically; byte-identical for equal truths: fixed zip dates)."""
        meta = {
            "format": TRUTH_FORMAT,
            "version": TRUTH_VERSION,
            "spec": self.spec.to_dict(),
            "surface_names": list(self.surface_names),
        }
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
            entries: list[tuple[str, NDArray[Any]]] = [
                ("meta", np.array(json.dumps(meta, sort_keys=True)))
            ]
            entries += [(name, getattr(self, name)) for name in self._ARRAYS]
            for name, array in entries:
                info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                data = io.BytesIO()
                np.lib.format.write_array(data, np.ascontiguousarray(array), allow_pickle=False)
                archive.writestr(info, data.getvalue())
        return atomic_write_bytes(path, buffer.getvalue(), overwrite=overwrite)

    @classmethod
    def load(cls, path: str | Path) -> Truth:
        """Read a truth written by :meth:`save`."""
        source = Path(path)
        try:
            with np.load(source, allow_pickle=False) as data:
                arrays = {name: data[name] for name in data.files}
        except FileNotFoundError:
            raise MapFormatError(f"{source}: no such file") from None
        except (OSError, ValueError, zipfile.BadZipFile) as exc:
            raise MapFormatError(f"{source}: not a truth .npz file: {exc}") from None
        missing = sorted({"meta", *cls._ARRAYS} - set(arrays))
        if missing:
            raise MapFormatError(f"{source}: not a respgrid truth file (missing {missing})")
        try:
            meta = json.loads(str(arrays.pop("meta").reshape(-1)[0]))
        except (ValueError, IndexError):
            raise MapFormatError(f"{source}: not a respgrid truth file (bad metadata)") from None
        if meta.get("format") != TRUTH_FORMAT or meta.get("version") != TRUTH_VERSION:
            raise MapFormatError(
                f"{source}: expected format {TRUTH_FORMAT!r} version {TRUTH_VERSION}, got "
                f"{meta.get('format')!r} version {meta.get('version')!r}"
            )
        return cls(
            spec=GridSpec.from_dict(meta["spec"]),
            surface_names=tuple(meta["surface_names"]),
            **arrays,
        )


# Bytes per cell of the truth arrays, their temporaries and the picture.
_TRUTH_BYTES_PER_CELL = 48


def default_spec(world: World, resolution: float = 0.04) -> GridSpec:
    """The world's bounds plus a margin of 5 cells, at ``resolution`` (default 4 cm)."""
    xmin, ymin, xmax, ymax = world.bounds
    pad = 5 * resolution
    return GridSpec.from_bounds(
        xmin - pad, ymin - pad, xmax + pad, ymax + pad, resolution=resolution
    )


def _mark(
    spec: GridSpec, x: NDArray[np.float64], y: NDArray[np.float64], out: NDArray[np.bool_]
) -> None:
    row, col = spec.to_cell(x, y)
    inside = spec.contains(row, col)
    out[row[inside], col[inside]] = True


def check_truth_memory(spec: GridSpec) -> None:
    """Refuse, before any work, a truth grid that does not fit in memory.

    Raises
    ------
    ConfigError
        The truth arrays (and their picture) over ``spec`` need more than is available.
    """
    require_memory(
        float(spec.rows) * float(spec.cols) * _TRUTH_BYTES_PER_CELL,
        f"the {spec.rows} x {spec.cols} truth grid of {spec.resolution:g} m cells",
        "use coarser cells (--resolution, default 0.04)",
        elements=float(spec.rows) * float(spec.cols),
    )


def occupied_cells(world: World, spec: GridSpec) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """``(occupied, interior)``: cells a surface passes through, and cells inside solids."""
    check_truth_memory(spec)
    occupied = np.zeros(spec.shape, dtype=bool)
    step = 0.25 * spec.resolution
    for line in world.polylines:
        for ax, ay, bx, by in line.segments:
            n = max(2, math.ceil(math.hypot(bx - ax, by - ay) / step) + 1)
            t = np.linspace(0.0, 1.0, n)
            _mark(spec, ax + t * (bx - ax), ay + t * (by - ay), occupied)
    for c in world.circles:
        n = max(8, math.ceil(2 * math.pi * c.radius / step))
        a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
        _mark(
            spec, c.centre[0] + c.radius * np.cos(a), c.centre[1] + c.radius * np.sin(a), occupied
        )
        _mark(spec, np.array([c.centre[0]]), np.array([c.centre[1]]), occupied)
    x, y = spec.cell_centres()
    interior = np.zeros(spec.shape, dtype=bool)
    for line in world.polylines:
        if line.solid:
            interior ^= point_in_polygon(x, y, line.points)  # even-odd, as in geometry
    for c in world.circles:
        interior |= np.hypot(x - c.centre[0], y - c.centre[1]) <= c.radius
    return occupied, interior


@numba.njit(cache=True, parallel=True)
def _cast(
    cones: Cones,
    p: NDArray[np.float64],
    walls: Walls,
    points: Points,
    hashed: SpatialHash,
    marks: Marks,
) -> None:
    # Numba's parallel loop loses writes made through a named-tuple argument: the loop sees
    # only local arrays, and the groups the helpers take are rebuilt from them.
    sx, sy, theta, half, rmax = cones.sx, cones.sy, cones.theta, cones.half, cones.rmax
    seg, seg_reflect, seg_rough = walls.seg, walls.reflect, walls.rough
    pt_xy, pt_kind, pt_radius, pt_reflect = points.xy, points.kind, points.radius, points.reflect
    hashed_ = SpatialHash(
        hashed.origin,
        hashed.cell,
        hashed.ny,
        hashed.nx,
        hashed.seg_start,
        hashed.seg_items,
        hashed.seg_cells,
        hashed.pt_start,
        hashed.pt_items,
        hashed.pt_cells,
    )
    seg_index = HashIndex(hashed.seg_start, hashed.seg_items, hashed.seg_cells)
    pt_index = HashIndex(hashed.pt_start, hashed.pt_items, hashed.pt_cells)
    gox, goy, res, rows, cols = marks.gox, marks.goy, marks.res, marks.rows, marks.cols
    seen, hit, answer = marks.seen, marks.hit, marks.answer
    seg_hit, seg_answer, pt_hit, pt_answer = (
        marks.seg_hit,
        marks.seg_answer,
        marks.pt_hit,
        marks.pt_answer,
    )
    n = sx.shape[0]
    blocks = max(1, min(n, 64))
    for b in numba.prange(blocks):
        near_seg = np.empty(seg.shape[0] + 1, dtype=np.int64)
        near_pt = np.empty(pt_xy.shape[0] + 1, dtype=np.int64)
        for i in range(b * n // blocks, (b + 1) * n // blocks):
            at = Reach(sx[i], sy[i], rmax[i])
            ns = gather(at, hashed_, seg_index, near_seg)
            npt = gather(at, hashed_, pt_index, near_pt)
            rays = min(_MAX_RAYS, max(3, math.ceil(2.0 * half[i] * rmax[i] / (0.5 * res)) + 1))
            for j in range(rays):
                phi = theta[i] - half[i] + 2.0 * half[i] * j / (rays - 1)
                ux, uy = math.cos(phi), math.sin(phi)
                best, kind, which, cos_inc = rmax[i], _NO_HIT, -1, 1.0
                for q in range(ns):
                    k = near_seg[q]
                    t, u = cross_seg(sx[i], sy[i], sx[i] + ux, sy[i] + uy, seg[k])
                    if 0.0 < t < best and 0.0 <= u <= 1.0:
                        dx, dy = seg[k, 2] - seg[k, 0], seg[k, 3] - seg[k, 1]
                        best, kind, which = t, _HIT_WALL, k
                        cos_inc = abs(ux * dy - uy * dx) / math.hypot(dx, dy)
                for q in range(npt):
                    k = near_pt[q]
                    if pt_kind[k] != POLE:
                        continue
                    cx, cy = pt_xy[k, 0] - sx[i], pt_xy[k, 1] - sy[i]
                    along = cx * ux + cy * uy
                    across2 = cx * cx + cy * cy - along * along
                    r = pt_radius[k]
                    if along > 0.0 and across2 < r * r:
                        t = along - math.sqrt(r * r - across2)
                        if 0.0 < t < best:
                            best, kind, which, cos_inc = t, _HIT_POLE, k, 1.0
                steps = int(best / (0.5 * res)) + 1
                for s in range(steps + 1):
                    d = min(best, s * 0.5 * res)
                    c = math.floor((sx[i] + d * ux - gox) / res)
                    rr = math.floor((sy[i] + d * uy - goy) / res)
                    if 0 <= rr < rows and 0 <= c < cols:
                        seen[rr, c] = True
                if kind == _NO_HIT:
                    continue
                c = math.floor((sx[i] + best * ux - gox) / res)
                rr = math.floor((sy[i] + best * uy - goy) / res)
                inside = 0 <= rr < rows and 0 <= c < cols
                # Would this surface answer a beam at this incidence and range? (critical angle)
                inc = math.acos(min(1.0, cos_inc))
                b_inc = beam(inc, p)
                if kind == _HIT_WALL:
                    amp = seg_reflect[which] * coherent(seg_rough[which], p[P_K])
                    ok = level(amp, b_inc, b_inc, 2.0 * best, p) > 0.0
                    rough = seg_rough[which]
                    if not ok and rough > 0.0:
                        share = math.sqrt(1.0 - math.exp(-((2.0 * p[P_K] * rough) ** 2)))
                        ok = (
                            level(
                                seg_reflect[which] * p[P_DIFFUSE] * share * cos_inc,
                                1.0,
                                1.0,
                                2.0 * best,
                                p,
                            )
                            > 0.0
                        )
                    seg_hit[which] = True
                    if ok:
                        seg_answer[which] = True
                else:
                    a = pt_radius[which]
                    amp = pt_reflect[which] * math.sqrt(a / (a + 2.0 * best))
                    ok = level(amp, 1.0, 1.0, 2.0 * best, p) > 0.0
                    pt_hit[which] = True
                    if ok:
                        pt_answer[which] = True
                if inside:
                    hit[rr, c] = True
                    if ok:
                        answer[rr, c] = True


def ground_truth(
    world: World, spec: GridSpec, run: RunLike, echo: EchoModel | None = None
) -> Truth:
    """The ground truth of ``run`` on ``spec``; see the module docstring.

    Parameters
    ----------
    world : World
        The run's world.
    spec : GridSpec
        The grid of the truth arrays (any resolution).
    run : SimRun
        A run of :func:`respgrid.sim.simulate` (its true sensor poses are used; any
        :class:`RunLike`).
    echo : EchoModel, optional
        Sets the critical angle used for ``specular_hard`` (default: the run's).

    Returns
    -------
    Truth

    Examples
    --------
    >>> from respgrid.sim import load_world, simulate
    >>> world = load_world("paper-lab")
    >>> truth = ground_truth(world, default_spec(world, 0.1), simulate(world, rng=0))
    >>> truth.occupied.shape, bool(truth.specular_hard.any())
    ((51, 70), True)
    """
    model = echo if echo is not None else run.echo
    g = world.geometry
    occupied, interior = occupied_cells(world, spec)
    rows, cols = spec.shape
    seen = np.zeros(spec.shape, dtype=bool)
    hit = np.zeros(spec.shape, dtype=bool)
    answer = np.zeros(spec.shape, dtype=bool)
    seg_hit = np.zeros(g.seg.shape[0], dtype=bool)
    seg_answer = np.zeros(g.seg.shape[0], dtype=bool)
    pt_hit = np.zeros(g.pt_xy.shape[0], dtype=bool)
    pt_answer = np.zeros(g.pt_xy.shape[0], dtype=bool)
    tr = run.true_readings
    mounts = run.rig.sensors
    half = np.array([0.5 * m.beam_width for m in mounts])[run.sensor_index]
    rmax = np.array([min(model.max_range, m.max_range) for m in mounts])[run.sensor_index]
    if len(tr):
        cones = Cones(
            sx=np.ascontiguousarray(tr.x),
            sy=np.ascontiguousarray(tr.y),
            theta=np.ascontiguousarray(tr.theta),
            half=half,
            rmax=rmax,
        )
        marks = Marks(
            gox=float(spec.origin[0]),
            goy=float(spec.origin[1]),
            res=float(spec.resolution),
            rows=rows,
            cols=cols,
            seen=seen,
            hit=hit,
            answer=answer,
            seg_hit=seg_hit,
            seg_answer=seg_answer,
            pt_hit=pt_hit,
            pt_answer=pt_answer,
        )
        _cast(cones, model.kernel_params(), g.walls(), g.points(), g.hashed(), marks)
    # A right-angle corner answers from anywhere inside it: its cell is never specular-hard.
    corners = np.flatnonzero(g.pt_kind == CORNER)
    if corners.size:
        row, col = spec.to_cell(g.pt_xy[corners, 0], g.pt_xy[corners, 1])
        ok = spec.contains(row, col)
        answer[row[ok], col[ok]] |= hit[row[ok], col[ok]]
    hit &= occupied | interior
    names = g.shape_names
    surface_seen = np.zeros(len(names), dtype=bool)
    surface_answer = np.zeros(len(names), dtype=bool)
    np.logical_or.at(surface_seen, g.seg_shape, seg_hit)
    np.logical_or.at(surface_answer, g.seg_shape, seg_answer)
    np.logical_or.at(surface_seen, g.pt_shape, pt_hit)
    np.logical_or.at(surface_answer, g.pt_shape, pt_answer)
    return Truth(
        spec=spec,
        occupied=occupied,
        interior=interior,
        seen=seen,
        hit=hit,
        specular_hard=hit & ~answer,
        robot_true=np.asarray(run.robot_true, dtype=np.float64),
        robot_odom=np.asarray(run.robot_odom, dtype=np.float64),
        sensor_true=np.column_stack([tr.x, tr.y, tr.theta]),
        surface_names=names,
        surface_seen=surface_seen,
        surface_specular_hard=surface_seen & ~surface_answer,
    )
