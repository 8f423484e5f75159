"""MAP inference of the forward map: EM from the response grid's map.

The E-step (:func:`respgrid.forward.kernels.e_step`) evaluates every reading under the current
map and gives each cell, per hypothesis (free; a surface of normal bin ``k``; omni), the change
in the log's log-likelihood that hypothesis makes with the rest of the map held (a mean-field,
Jacobi step: every cell against the same map, so the order of cells cannot matter). The
M-step sets each cell's posterior over its hypotheses from that evidence and its prior, damped
(a share ``damping`` of the new posterior), and re-estimates the answer model (critical angle,
reflectivities) from the expected answers (:func:`respgrid.forward.model.fit_answer_model`).

Stopping rule: stop after the first iteration in which no observed cell's p(occupied) moved by
more than ``tolerance``, or after ``max_iterations``. Everything is deterministic: the
readings are processed in fixed chunks summed in order, whatever the number of threads.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from respgrid.errors import ConfigError
from respgrid.forward import kernels
from respgrid.forward.map import ForwardMap, FitReport
from respgrid.forward.model import (
    COVERAGE_BINS,
    READING_COLUMNS,
    AnswerModel,
    ForwardOptions,
    fit_answer_model,
)
from respgrid.grid import GridSpec
from respgrid.mapper import ResponseGrid
from respgrid.sonar import NoEchoPolicy, SonarModel

__all__ = ["forward_map"]

# The response grid the EM starts from (issue 14: "started from the response grid's map").
_START_DIRECTIONS = 8
_START_CLIP = 0.02
# Expected exposures below which the answer model is not re-estimated (too few surfaces yet).
_MIN_EXPOSURE = 50.0


def _as_array(name: str, value: ArrayLike, count: int | None) -> NDArray[np.float64]:
    arr = np.ascontiguousarray(np.atleast_1d(np.asarray(value, dtype=np.float64)))
    if arr.ndim != 1 or (count is not None and arr.shape[0] != count):
        want = f"({count},)" if count is not None else "one dimension"
        raise ConfigError(f"forward_map: {name} has shape {arr.shape}, expected {want}")
    return arr


def _reading_rows(
    arrays: tuple[NDArray[np.float64], ...], models: Sequence[SonarModel]
) -> tuple[NDArray[np.float64], int]:
    """The kernels' reading rows (:data:`READING_COLUMNS`) of the usable readings; skipped count."""
    xs, ys, ths, rs = arrays
    half = np.array([m.beam_width / 2.0 for m in models])
    rmin = np.array([m.min_range for m in models])
    rmax = np.array([m.max_range for m in models])
    ignore = np.array([m.no_echo == NoEchoPolicy.IGNORE.value for m in models])
    pose_ok = np.isfinite(xs) & np.isfinite(ys) & np.isfinite(ths)
    with np.errstate(invalid="ignore"):
        no_echo = rs >= rmax
        valid = pose_ok & ~np.isnan(rs) & (rs >= 0.0) & (rs >= rmin) & ~(no_echo & ignore)
    rows = np.empty((int(valid.sum()), len(READING_COLUMNS)), dtype=np.float64)
    cols = (xs, ys, ths, np.where(no_echo, rmax, rs), half, rmin, rmax, no_echo.astype(float))
    for j, column in enumerate(cols):
        rows[:, j] = column[valid]
    return rows, int((~valid).sum())


def _likely_orientation(orient: NDArray[np.float64]) -> NDArray[np.int64]:
    """Each cell's most likely normal bin, or ``K`` (omni) where omni is more likely than not."""
    k = orient.shape[0] - 1
    out = np.argmax(orient[:k], axis=0).astype(np.int64)
    out[orient[k] > 0.5] = k
    return out


def _windowed(values: NDArray[np.float64], gamma_bins: int) -> NDArray[np.float64]:
    """``out[k] = sum of values[m]`` over the bearing bins ``m`` within ``gamma_bins`` of ``k``."""
    out = np.zeros_like(values)
    for d in range(-(gamma_bins - 1), gamma_bins):
        out += np.roll(values, d, axis=0)
    return out


def _posterior(
    acc: kernels.Accumulators, answer: AnswerModel, options: ForwardOptions
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The M-step of the map: p(occupied) and the orientation posterior given occupied.

    With ``C_m`` and ``P_m`` a cell's expected causes and passes from bearing bin ``m``, a
    surface of normal bin ``k`` against a free cell gains ``sum_m C_m log(rho_k(m) / eps_c)
    + P_m log(1 - rho_k(m))`` (the expected complete-data log-likelihood, Thrun 2003), with
    ``rho_k(m)`` = ``rho_hi`` within the critical angle, ``rho_lo`` beyond it; omni answers
    with ``rho_omni`` from everywhere.
    """
    k = options.orientations
    causes = acc.causes.sum(axis=0)
    passes = acc.passes.sum(axis=0)
    if options.exact:
        log_joint = np.empty((k + 1, *causes.shape[1:]))
        log_joint[:k] = (
            math.log(options.prior * (1.0 - options.omni_prior) / k) + passes.sum(axis=0)
            + _windowed(causes, answer.gamma_bins)
        )  # fmt: skip
        log_joint[k] = math.log(options.prior * options.omni_prior) + acc.omni.sum(axis=0)
        return _normalise(log_joint, options.prior)
    c_all, p_all = causes.sum(axis=0), passes.sum(axis=0)
    floor = math.log(options.eps_cause)

    def gain(rate: float) -> tuple[float, float]:
        return math.log(rate) - floor, math.log1p(-rate)

    hi_c, hi_p = gain(answer.rho_hi)
    lo_c, lo_p = gain(answer.rho_lo)
    om_c, om_p = gain(answer.rho_omni)
    log_joint = np.empty((k + 1, *c_all.shape))
    log_joint[:k] = (
        math.log(options.prior * (1.0 - options.omni_prior) / k)
        + c_all * lo_c + p_all * lo_p
        + _windowed(causes * (hi_c - lo_c) + passes * (hi_p - lo_p), answer.gamma_bins)
    )  # fmt: skip
    log_joint[k] = math.log(options.prior * options.omni_prior) + c_all * om_c + p_all * om_p
    return _normalise(log_joint, options.prior)


def _normalise(
    log_joint: NDArray[np.float64], prior: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """p(occupied) and the orientation posterior from the log joint of each occupied state."""
    top = np.maximum(log_joint.max(axis=0), math.log1p(-prior))
    weights = np.exp(log_joint - top)
    occupied = weights.sum(axis=0)
    free = np.exp(math.log1p(-prior) - top)
    return occupied / (occupied + free), weights / occupied


def forward_map(
    spec: GridSpec, sonar: SonarModel | Sequence[SonarModel] | None,
    x: ArrayLike, y: ArrayLike, theta: ArrayLike, r: ArrayLike, *,
    t: ArrayLike | None = None, seed: int = 0, options: ForwardOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ForwardMap:  # fmt: skip
    """The MAP map of a log under the forward sensor model (``docs/forward-map.md``).

    Parameters
    ----------
    spec : GridSpec
        Cells and their place in the map frame.
    sonar : SonarModel or sequence of SonarModel
        One model for every reading or one per reading (``None``: ``SonarModel()``).
    x, y, theta, r : array_like, shape (N,)
        Sensor poses in the map frame (m, rad) and ranges (m; ``inf`` or ``>= max_range`` is no
        echo), as :meth:`ResponseGrid.update_many` takes them. Invalid readings are skipped.
    t : array_like, shape (N,), optional
        Log times (s); recorded, not used by the model.
    seed : int
        Recorded with the map. The inference draws no random numbers: a build is the same for
        every seed and every thread count.
    options : ForwardOptions, optional
        Model and inference settings; default ``ForwardOptions()``.
    progress : callable, optional
        ``progress(iteration, max_iterations)`` after each EM iteration.

    Returns
    -------
    ForwardMap

    Examples
    --------
    >>> spec = GridSpec.from_bounds(0.0, 0.0, 3.0, 2.0, resolution=0.05)
    >>> fm = forward_map(spec, SonarModel(), [0.5] * 4, [1.0] * 4, [0.0] * 4, [2.0] * 4)
    >>> row, col = spec.to_cell(2.5, 1.0)
    >>> bool(fm.occupancy()[row, col] > 0.5), fm.occupancy()[0, 0] == 0.5
    (True, True)
    """
    if not isinstance(spec, GridSpec):
        raise ConfigError(f"spec must be a GridSpec (got {type(spec).__name__})")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise ConfigError(f"seed must be an integer (got {seed!r})")
    options = ForwardOptions() if options is None else options
    xs = _as_array("x", x, None)
    count = xs.shape[0]
    ys, ths, rs = (_as_array(n, v, count) for n, v in (("y", y), ("theta", theta), ("r", r)))
    ts = None if t is None else _as_array("t", t, count)
    default = SonarModel() if sonar is None else sonar
    if isinstance(default, SonarModel):
        models: Sequence[SonarModel] = [default] * count
        per_reading = None
    else:
        models = list(default)
        if len(models) != count:
            raise ConfigError(f"forward_map: got {len(models)} sonar models for {count} readings")
        if not all(isinstance(m, SonarModel) for m in models):
            raise ConfigError("forward_map: sonar must be a SonarModel or a sequence of them")
        per_reading = models
        default = models[0] if models else SonarModel()
    start = ResponseGrid(spec, default, "bayes", _START_DIRECTIONS, coverage=False)
    start.update_many(xs, ys, ths, rs, t=ts, sonar=per_reading)
    params, skipped = _reading_rows((xs, ys, ths, rs), models)
    k = options.orientations
    p = np.clip(start.occupancy(), _START_CLIP, 1.0 - _START_CLIP)
    orient = np.full((k + 1, *spec.shape), (1.0 - options.omni_prior) / k)
    orient[k] = options.omni_prior
    answer = options.initial_answer()
    physics = options.physics()
    grid = np.array([spec.origin[0], spec.origin[1], spec.resolution])
    chunks = kernels.CHUNKS
    acc = kernels.Accumulators(
        causes=np.zeros((chunks, k, *spec.shape)), passes=np.zeros((chunks, k, *spec.shape)),
        omni=np.zeros((chunks, *spec.shape)), stats=np.zeros((chunks, 2, k // 2 + 2)),
        seen=np.zeros((chunks, *spec.shape), dtype=np.uint8), loglik=np.zeros(chunks),
    )  # fmt: skip
    table = np.zeros((k, *spec.shape))
    history: list[float] = []
    iterations = 0
    converged = False
    for iterations in range(1, options.max_iterations + 1):
        kernels.answer_table(p, orient, answer, table)
        kmap = _likely_orientation(orient)
        kernels.e_step(params, kernels.CellState(p=p, table=table, kmap=kmap), grid,
                       (answer, physics), acc)  # fmt: skip
        history.append(float(acc.loglik.sum()))
        p_new, orient_new = _posterior(acc, answer, options)
        observed = np.bitwise_or.reduce(acc.seen, axis=0) > 0
        step = float(np.abs(p_new - p)[observed].max()) if observed.any() else 0.0
        eta = options.damping
        p = (1.0 - eta) * p + eta * p_new
        orient = (1.0 - eta) * orient + eta * orient_new
        stats = acc.stats.sum(axis=0)
        if options.fit_answer and stats[1, :-1].sum() > _MIN_EXPOSURE:
            answer = fit_answer_model(
                stats[0, :-1], stats[1, :-1], (float(stats[0, -1]), float(stats[1, -1])), k
            )
        if progress is not None:
            progress(iterations, options.max_iterations)
        if eta * step <= options.tolerance:
            converged = True
            break
    seen_bits = np.bitwise_or.reduce(acc.seen, axis=0)
    report = FitReport(
        iterations=iterations, converged=converged, log_likelihood=tuple(history),
        critical_angle=answer.gamma_bins * math.pi / k, rho_hi=answer.rho_hi,
        rho_lo=answer.rho_lo, rho_omni=answer.rho_omni,
    )  # fmt: skip
    assert COVERAGE_BINS == 8  # one uint8 of coverage bits per cell
    return ForwardMap(
        spec=spec, sonar=default, probability=p, orientation=orient, seen_bits=seen_bits,
        report=report, counts=(int(params.shape[0]), skipped), seed=int(seed), options=options,
    )  # fmt: skip
