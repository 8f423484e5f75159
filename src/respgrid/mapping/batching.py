"""Packing readings for the kernels: sonar models resolved per grid, parameter rows filled.

Free functions over a :class:`Packing`, the grid's constants that packing needs (made once
per grid). :func:`resolve` turns a :class:`~respgrid.core.sonar.SonarModel` into the
constants the kernels use (once per model and grid); :func:`pack_batch` fills the parameter
rows (:data:`respgrid.core.params.PARAM_COLUMNS`) of a batch through
:func:`respgrid.fusion.kernels.fill_params`, and a single update packs its row with
:func:`respgrid.fusion.kernels.pack_one`: the same :func:`~respgrid.fusion.kernels.pack_reading`
either way. ``update_many`` feeds :func:`pack_batch` pieces of :data:`BATCH_READINGS`
readings through a per-thread buffer (:func:`scratch_buffer`).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from respgrid.core.grid import GridSpec
from respgrid.core.params import (
    FORGETTING_COLUMNS,
    M_COS_HALF,
    M_D_FRONT,
    M_HALF,
    M_IGNORE_NO_ECHO,
    M_RMAX,
    M_RMIN,
    M_SIN_HALF,
    M_TOL,
    MODEL_COLUMNS,
    PARAM_COLUMNS,
)
from respgrid.core.sonar import NoEchoPolicy, SonarModel
from respgrid.errors import ConfigError
from respgrid.fusion import FusionRule, dispatch, kernels

__all__ = [
    "BATCH_READINGS",
    "BatchReadings",
    "Packing",
    "Resolved",
    "arc_delta",
    "arc_delta_one",
    "models_for",
    "pack_batch",
    "resolve",
    "scratch_buffer",
]

# update_many works in pieces of this many readings (see there).
BATCH_READINGS = 16384
# Below this a batch's parameters are filled on one thread (chunks of 4096 in parallel).
_PARALLEL_FILL_MIN_READINGS = 8192
_THREAD = threading.local()


def scratch_buffer(width: int) -> NDArray[np.float64]:
    """This thread's flat parameter buffer for one piece of a batch (2 MB, made once)."""
    buffer: NDArray[np.float64] | None = getattr(_THREAD, "params", None)
    if buffer is None or buffer.shape[0] < BATCH_READINGS * width:
        buffer = np.empty(BATCH_READINGS * width, dtype=np.float64)
        _THREAD.params = buffer
    return buffer


class Resolved(NamedTuple):
    """A sonar model's constants for one grid (metres, radians, the rule's front value), and
    the same as the kernels' model row, ``(1, len(MODEL_COLUMNS))``."""

    half: float
    rmin: float
    rmax: float
    tol: float
    alpha: float
    cap: float
    d_front: float
    ignore_no_echo: bool
    model: NDArray[np.float64]


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Packing:
    """What packing a grid's readings needs, fixed when the grid is made.

    Parameters
    ----------
    rule : FusionRule
        The grid's fusion rule.
    resolution : float
        Cell side in metres.
    directions : int
        Number of direction bins.
    bounds : array, shape (4,)
        The grid's ``xmin, ymin, xmax, ymax``.
    sonar : SonarModel
        The grid's default sensor model.
    forgetting : bool
        Whether rows carry the reading's time (column ``respgrid.core.params.T``).
    resolved : dict
        The models resolved so far (filled by :func:`resolve`).
    """

    rule: FusionRule
    resolution: float
    directions: int
    bounds: NDArray[np.float64]
    sonar: SonarModel
    forgetting: bool = False
    resolved: dict[SonarModel, Resolved] = field(default_factory=dict)

    @classmethod
    def for_grid(
        cls,
        spec: GridSpec,
        rule: FusionRule,
        directions: int,
        sonar: SonarModel,
        *,
        forgetting: bool = False,
    ) -> Packing:
        """The packing of a grid of ``spec`` with this rule, bins and default model."""
        bounds = np.array(spec.bounds, dtype=np.float64)
        return cls(
            rule=rule,
            resolution=spec.resolution,
            directions=int(directions),
            bounds=bounds,
            sonar=sonar,
            forgetting=forgetting,
        )

    @property
    def width(self) -> int:
        """Columns of a parameter row: ``PARAM_COLUMNS``, and the time with forgetting."""
        return len(FORGETTING_COLUMNS) if self.forgetting else len(PARAM_COLUMNS)


class BatchReadings(NamedTuple):
    """A batch of readings, float64 ``(N,)`` arrays in the map frame; ``t`` (seconds) or
    ``None``."""

    x: NDArray[np.float64]
    y: NDArray[np.float64]
    theta: NDArray[np.float64]
    r: NDArray[np.float64]
    t: NDArray[np.float64] | None = None


def resolve(packing: Packing, sonar: SonarModel) -> Resolved:
    """``sonar``'s constants for the grid of ``packing`` (computed once per model)."""
    cached = packing.resolved.get(sonar)
    if cached is not None:
        return cached
    d_front = packing.rule.front_delta(sonar)
    half = 0.5 * sonar.beam_width
    ignore = sonar.no_echo == NoEchoPolicy.IGNORE.value
    model = np.empty((1, len(MODEL_COLUMNS)), dtype=np.float64)
    model[0, M_HALF], model[0, M_RMIN], model[0, M_RMAX] = half, sonar.min_range, sonar.max_range
    model[0, M_TOL], model[0, M_D_FRONT] = sonar.tol_for(packing.resolution), d_front
    model[0, M_IGNORE_NO_ECHO] = float(ignore)
    model[0, M_COS_HALF], model[0, M_SIN_HALF] = math.cos(half), math.sin(half)
    resolved = Resolved(
        half=half,
        rmin=sonar.min_range,
        rmax=sonar.max_range,
        tol=sonar.tol_for(packing.resolution),
        alpha=sonar.alpha_for(packing.resolution),
        cap=sonar.echo_cap,
        d_front=d_front,
        ignore_no_echo=ignore,
        model=model,
    )
    packing.resolved[sonar] = resolved
    return resolved


def arc_delta(rule: FusionRule, p_echo: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rule's arc delta of echo probabilities ``p_echo``."""
    return rule.arc_delta(p_echo)


def _arc_deltas(rule: FusionRule, p: Resolved, rs: NDArray[np.float64]) -> NDArray[np.float64]:
    # Each reading's arc delta, min(alpha / r, cap) through the rule (eq. 10, 20), in numpy
    # as arc_delta_one computes it; the ranges that are no echo, or invalid, take r = 1 and
    # pack_reading ignores their value.
    echo = (rs > 0.0) & (rs < p.rmax)
    safe_r = np.where(echo, rs, 1.0)
    with np.errstate(invalid="ignore"):
        return arc_delta(rule, np.minimum(p.alpha / safe_r, p.cap))


def arc_delta_one(packing: Packing, p: Resolved, r: float) -> float:
    """The arc delta of one reading of range ``r`` under ``p``, as :func:`pack_batch`
    computes it for a batch (0.0 where the packing ignores it)."""
    if not (0.0 <= r < p.rmax):
        return 0.0
    safe_r = r if r > 0.0 else 1.0
    return float(arc_delta(packing.rule, np.array(min(p.alpha / safe_r, p.cap))))


def models_for(
    packing: Packing, sonar: SonarModel | Sequence[SonarModel] | None, count: int
) -> list[tuple[SonarModel, NDArray[np.intp] | slice]]:
    """The sonar models of ``count`` readings, each with the readings it applies to.

    ``sonar`` is ``None`` (the grid's model), one model or one per reading.

    Raises
    ------
    ConfigError
        A sequence of the wrong length, or an element that is not a SonarModel.
    """
    if sonar is None:
        return [(packing.sonar, slice(None))]
    if isinstance(sonar, SonarModel):
        return [(sonar, slice(None))]
    models = list(sonar)
    if len(models) != count:
        raise ConfigError(f"update_many: got {len(models)} sonar models for {count} readings")
    groups: dict[SonarModel, list[int]] = {}
    for i, model in enumerate(models):
        if not isinstance(model, SonarModel):
            raise ConfigError(
                f"update_many: sonar[{i}] is not a SonarModel ({type(model).__name__})"
            )
        groups.setdefault(model, []).append(i)
    return [(m, np.asarray(ix, dtype=np.intp)) for m, ix in groups.items()]


def pack_batch(
    packing: Packing,
    readings: BatchReadings,
    sonar: SonarModel | Sequence[SonarModel] | None = None,
    scratch: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], int]:
    """``(params, clipped)``: the parameter rows of the readings to apply, in order, and how
    many of their cones reach beyond the grid.

    Skipped: a non-finite pose, a range NaN, negative or below min_range, a no-echo
    reading under ``no_echo="ignore"`` and, with forgetting, a reading without a finite
    time. With forgetting (and times), a last column holds each reading's time
    (``respgrid.core.params.FORGETTING_COLUMNS``). ``params`` live in the flat ``scratch``
    when it is large enough (overwritten by the next batch), else in a new array.

    Examples
    --------
    >>> from respgrid.fusion import get_rule
    >>> spec = GridSpec.from_bounds(0.0, 0.0, 4.0, 4.0, resolution=0.1)
    >>> packing = Packing.for_grid(spec, get_rule("bayes"), 8, SonarModel())
    >>> one = np.array([1.0])
    >>> params, clipped = pack_batch(packing, BatchReadings(one, one, one * 0.0, one * 2.0))
    >>> params.shape, clipped
    ((1, 15), 0)
    """
    xs, ys, ths, rs, ts = readings
    count = xs.shape[0]
    forget = packing.forgetting and ts is not None
    width = len(FORGETTING_COLUMNS) if forget else len(PARAM_COLUMNS)
    groups = models_for(packing, sonar, count)
    models = np.empty((len(groups), len(MODEL_COLUMNS)), dtype=np.float64)
    model_of = np.empty(0 if len(groups) == 1 else count, dtype=np.int64)
    arc = np.empty(count, dtype=np.float64)
    for m, (model, idx) in enumerate(groups):
        p = resolve(packing, model)
        models[m] = p.model[0]
        if model_of.shape[0]:
            model_of[idx] = m
        arc[idx] = _arc_deltas(packing.rule, p, rs[idx])
    if scratch is not None and scratch.shape[0] >= count * width:
        params = scratch[: count * width].reshape(count, width)  # C-contiguous
    else:
        params = np.empty((count, width), dtype=np.float64)
    times = ts if forget and ts is not None else np.empty(0, dtype=np.float64)
    kept, clipped = dispatch.fill_params(
        kernels.ReadingArrays(xs, ys, ths, rs, times, arc),
        kernels.Models(models, model_of),
        kernels.PackGrid(packing.directions, packing.bounds),
        params,
        parallel=count >= _PARALLEL_FILL_MIN_READINGS and numba.get_num_threads() > 1,
    )
    return params[:kept], clipped
