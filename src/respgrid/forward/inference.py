"""MAP inference of the forward map: EM from the response grid's map.

The E-step (:func:`respgrid.forward.kernels.e_step`) evaluates every reading under the current
map and gives each cell, per hypothesis (free; a surface of normal bin ``k``; omni), the change
in the log's log-likelihood that hypothesis makes with the rest of the map held (a mean-field,
Jacobi step: every cell against the same map, so the order of cells cannot matter). The
M-step sets each cell's posterior over its hypotheses from that evidence and its prior, damped
(a share ``damping`` of the new posterior), and re-estimates the answer model (critical angle,
reflectivities) from the expected answers (:func:`respgrid.forward.model.fit_answer_model`).

Stopping rule: stop after the first iteration in which no observed cell's p(occupied) moved by
more than ``tolerance``, or in which the log-likelihood gained by the previous update was at
most ``gain_tolerance`` nats per reading, or after ``max_iterations``. Everything is
deterministic: the readings are processed in fixed chunks summed in order, whatever the
number of threads.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from respgrid.core.grid import GridSpec
from respgrid.core.sonar import NoEchoPolicy, SonarModel
from respgrid.errors import ConfigError
from respgrid.forward import kernels
from respgrid.forward.fuse import rank_fuse
from respgrid.forward.map import FitReport, ForwardMap
from respgrid.forward.model import (
    C_NO_ECHO,
    C_R,
    C_THETA,
    C_X,
    C_Y,
    COVERAGE_BINS,
    READING_COLUMNS,
    AnswerModel,
    ForwardOptions,
    continuity_log_prior,
    fit_answer_model,
    fit_falloff,
    sweep_visibility,
)
from respgrid.forward.poses import (
    PoseCorrection,
    PoseGraphOptions,
    correct_sweep_poses,
    graph_options,
)
from respgrid.forward.rcd import sweeps
from respgrid.mapping.mapper import ResponseGrid

__all__ = ["forward_map"]

# The EM starts from a response grid's map (issue 14: "started from the response grid's
# map"; ForwardOptions.start and start_directions say which), clipped to this margin.
_START_CLIP = 0.02
# A normal bin stands out when its posterior is this many times the mean of the bins.
_PEAKED = 4.0
# p(R) above which a direction bin of the starting response grid counts as answered.
_RESPONSE_SEEN = 0.6
# E-steps before the log-likelihood gain may stop the EM (ForwardOptions.gain_tolerance).
_GAIN_AFTER = 3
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


def _corrected_poses(
    poses: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]],
    r: NDArray[np.float64],
    models: Sequence[SonarModel],
    graph: PoseGraphOptions,
) -> tuple[tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]], PoseCorrection]:
    """The readings' sensor poses corrected by the sweep pose graph (readings with a pose
    that is not finite are left out of it and kept as they are)."""
    x, y, theta = poses
    finite = np.isfinite(x) & np.isfinite(y) & np.isfinite(theta)
    reach = np.array([m.max_range for m in models]) if models else np.zeros(0)
    with np.errstate(invalid="ignore"):
        echo = np.where(np.isfinite(r) & (r < reach), r, math.inf)
    fix = correct_sweep_poses(x[finite], y[finite], theta[finite], echo[finite], math.inf, graph)
    out = []
    for whole, part in zip(poses, (fix.x, fix.y, fix.theta), strict=True):
        column = whole.copy()
        column[finite] = part
        out.append(column)
    return (out[0], out[1], out[2]), fix


def _initial_orientation(
    responses: NDArray[np.float64], options: ForwardOptions
) -> NDArray[np.float64]:
    """The orientation posterior EM starts from: where the response grid holds a response, half
    the specular mass on the normal bins that face the direction of its strongest one."""
    k = options.orientations
    n = responses.shape[0]
    orient = np.full((k + 1, *responses.shape[1:]), (1.0 - options.omni_prior) / k)
    orient[k] = options.omni_prior
    strongest = np.argmax(responses, axis=0)
    answered = responses.max(axis=0) > _RESPONSE_SEEN
    # A surface answers a ray along its normal: the normal bin of the ray's direction.
    normal = np.floor(((strongest + 0.5) * (2.0 * math.pi / n) % math.pi) / (math.pi / k))
    normal = np.minimum(normal.astype(np.int64), k - 1)
    width = max(1, round(options.initial_critical_angle / (math.pi / k)))
    peak = np.zeros_like(orient[:k])
    for d in range(-(width - 1), width):
        np.put_along_axis(peak, ((normal + d) % k)[None], 1.0, axis=0)
    peak *= (1.0 - options.omni_prior) / peak.sum(axis=0, keepdims=True)
    orient[:k] = np.where(answered, 0.5 * orient[:k] + 0.5 * peak, orient[:k])
    return orient


def _likely_orientation(orient: NDArray[np.float64]) -> NDArray[np.int64]:
    """Each cell's most likely normal bin; ``K`` (omni) where omni is more likely than not,
    -1 where no normal bin stands out (the answer model's M-step and the mirrors skip it)."""
    k = orient.shape[0] - 1
    out: NDArray[np.int64] = np.argmax(orient[:k], axis=0).astype(np.int64)
    flat = orient[:k].max(axis=0) < _PEAKED * orient[:k].mean(axis=0)
    out[flat] = -1
    out[orient[k] > 0.5] = k
    return out


def _orientation_prior(
    p: NDArray[np.float64], orient: NDArray[np.float64], options: ForwardOptions
) -> NDArray[np.float64]:
    """The prior over an occupied cell's surface state, ``(K + 1, rows, cols)``: surfaces are
    continuous, so a share ``smoothness`` (times the occupied mass of the 8 neighbours, up to
    2 cells) follows the neighbours' orientations; the rest is uniform over the normal bins,
    ``omni_prior`` on omni."""
    k = options.orientations
    base = np.full(k + 1, (1.0 - options.omni_prior) / k)
    base[k] = options.omni_prior
    if options.smoothness == 0.0:
        return np.broadcast_to(base[:, None, None], orient.shape)
    mass = p[None] * orient
    padded = np.pad(mass, ((0, 0), (1, 1), (1, 1)))
    rows, cols = p.shape
    around = np.zeros_like(mass)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr or dc:
                around += padded[:, 1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols]
    total = around.sum(axis=0)
    share = around / np.maximum(total, 1e-12)
    weight = options.smoothness * np.minimum(total / 2.0, 1.0)
    return np.asarray((1.0 - weight) * base[:, None, None] + weight * share, dtype=np.float64)


def _posterior(
    acc: kernels.Accumulators,
    answer: AnswerModel,
    options: ForwardOptions,
    current: tuple[NDArray[np.float64], NDArray[np.float64]],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The M-step of the map: p(occupied) and the orientation posterior given occupied.

    With ``C_m`` and ``P_m`` a cell's expected causes and passes from bearing bin ``m``, a
    surface of normal bin ``k`` against a free cell gains ``sum_m C_m log(rho_k(m) / eps_c)
    + P_m log(1 - rho_k(m))`` (the expected complete-data log-likelihood, Thrun 2003), with
    ``rho_k(m)`` = ``rho_hi`` within the critical angle, ``rho_lo`` beyond it; omni answers
    with ``rho_omni`` from everywhere. The prior of a surface of normal bin ``k`` carries the
    surface-continuity factor of :func:`continuity_log_prior` (``options.continuity``).
    """
    k = options.orientations
    p_map, orient_map = current
    floor = math.log(options.eps_cause)
    gains = np.array(
        [
            [math.log(rate) - floor, math.log1p(-rate)]
            for rate in (answer.rho_hi, answer.rho_lo, answer.rho_omni)
        ]
    )
    log_prior = math.log(options.prior) + np.log(_orientation_prior(p_map, orient_map, options))
    if options.continuity > 0.0:
        log_prior[:k] += continuity_log_prior(p_map, k, options.continuity)
    log_prior = np.ascontiguousarray(log_prior)
    shape = acc.causes.shape[2:]
    p = np.empty(shape)
    orient = np.empty((k + 1, *shape))
    passes = acc.passes.sum(axis=0)
    grouped = acc.grouped.sum(axis=0) if options.redundancy != "independent" else passes
    scope = {"all": (grouped, grouped, grouped), "lo": (passes, grouped, passes)}
    facing = acc.facing.sum(axis=0) if options.answer_falloff else acc.facing[0]
    kernels.posterior(
        (acc.causes.sum(axis=0), facing),
        scope[options.redundancy_scope],
        gains,
        (log_prior, math.log1p(-options.prior)),
        answer.window,
        (p, orient),
    )
    return p, orient


class _Fit(NamedTuple):
    """One EM over the log at one set of sensor poses (:func:`_em`)."""

    poses: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]
    p: NDArray[np.float64]
    orient: NDArray[np.float64]
    answer: AnswerModel
    swept: float | None
    history: list[float]
    iterations: int
    converged: bool
    seen_bits: NDArray[np.uint8]
    used: int
    skipped: int


def _em(
    spec: GridSpec,
    sonar: tuple[SonarModel, Sequence[SonarModel] | None, Sequence[SonarModel]],
    poses: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]],
    readings: tuple[NDArray[np.float64], NDArray[np.float64] | None],
    options: ForwardOptions,
    progress: Callable[[int, int], None] | None,
) -> _Fit:
    """The EM of the map (module docstring) with the readings at ``poses``."""
    default, per_reading, models = sonar
    xs, ys, ths = poses
    rs, ts = readings
    start = ResponseGrid(
        spec, default, options.start, options.start_directions, coverage=False, hits=True
    )
    start.update_many(xs, ys, ths, rs, t=ts, sonar=per_reading)
    params, skipped = _reading_rows((xs, ys, ths, rs), models)
    k = options.orientations
    # Cells no cone of the start touched (beyond every arc, or outside every nominal cone but
    # within the visibility angle) start at the prior, not at the start's "no evidence".
    p = np.where(
        start.hits() > 0, np.clip(start.occupancy(), _START_CLIP, 1.0 - _START_CLIP), options.prior
    )
    orient = _initial_orientation(start.responses(), options)
    answer = options.initial_answer()
    swept = None
    if options.sweeps and options.visibility and params.shape[0]:
        echo_r = np.where(params[:, C_NO_ECHO] > 0.5, math.inf, params[:, C_R])
        swept = sweep_visibility(
            params[:, C_X],
            params[:, C_Y],
            params[:, C_THETA],
            echo_r,
            math.inf,
            options.sweep_scale,
        )
    if swept is not None:
        answer = answer._replace(gamma_bins=max(1, round(swept / (math.pi / k))))
    physics = options.physics()
    grid = np.array([spec.origin[0], spec.origin[1], spec.resolution])
    acc = kernels.empty_accumulators(
        k,
        spec.shape,
        grouped=options.redundancy != "independent",
        facing=options.answer_falloff and options.visibility,
    )
    state: kernels.CellState | None = None
    history: list[float] = []
    iterations = 0
    converged = False
    for iterations in range(1, options.max_iterations + 1):
        state = kernels.cell_state(p, orient, answer, _likely_orientation(orient), state)
        kernels.e_step(params, state, grid, (answer, physics), acc)
        history.append(float(acc.loglik.sum()))
        p_new, orient_new = _posterior(acc, answer, options, (p, orient))
        observed = np.bitwise_or.reduce(acc.seen, axis=0) > 0
        step = float(np.abs(p_new - p)[observed].max()) if observed.any() else 0.0
        eta = options.damping
        p = (1.0 - eta) * p + eta * p_new
        orient = (1.0 - eta) * orient + eta * orient_new
        stats = acc.stats.sum(axis=0)
        if options.fit_answer and stats[1, :-1].sum() > _MIN_EXPOSURE:
            fitted = fit_answer_model(
                stats[0, :-1], stats[1, :-1], (float(stats[0, -1]), float(stats[1, -1])), k
            )
            # The critical angle and the reflectivity come from the log; the rates of turned-away
            # and omni surfaces stay fixed (fitted, they drift up: docs/forward-map.md, 5).
            gamma_bins = answer.gamma_bins if swept is not None else fitted.gamma_bins
            answer = answer._replace(gamma_bins=gamma_bins, rho_hi=fitted.rho_hi)
            if options.answer_falloff and options.visibility:
                rho_hi, falloff = fit_falloff(stats[0, :-1], stats[1, :-1], answer, k)
                answer = answer._replace(rho_hi=rho_hi, falloff=falloff)
        if progress is not None:
            progress(iterations, options.max_iterations)
        # The E-step's log-likelihood is that of the map before this iteration's update: the
        # gain of the previous update is the difference of the last two.
        # The rule holds from the fourth E-step on: the first updates move the start's cells by
        # halves, whatever the gain.
        gained = (
            (history[-1] - history[-2]) / max(params.shape[0], 1)
            if iterations > _GAIN_AFTER
            else None
        )
        if eta * step <= options.tolerance or (
            gained is not None and options.gain_tolerance > 0 and gained <= options.gain_tolerance
        ):
            converged = True
            break
    seen_bits = np.bitwise_or.reduce(acc.seen, axis=0)
    return _Fit(
        poses=poses,
        p=p,
        orient=orient,
        answer=answer,
        swept=swept,
        history=history,
        iterations=iterations,
        converged=converged,
        seen_bits=seen_bits,
        used=int(params.shape[0]),
        skipped=skipped,
    )


class PoseChoice(NamedTuple):
    """How :func:`_choose_poses` chose: the log-likelihood per reading at the logged and at
    the corrected poses (nats) of the E-step of iteration ``iteration`` (the last both EMs
    ran), and whether the graph's own test kept the correction."""

    logged: float
    corrected: float
    test_kept: bool
    iteration: int


def _held_out(
    spec: GridSpec,
    sonar: tuple[SonarModel, Sequence[SonarModel] | None, Sequence[SonarModel]],
    poses: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]],
    readings: tuple[NDArray[np.float64], NDArray[np.float64] | None],
    folds: Sequence[NDArray[np.bool_]],
    options: ForwardOptions,
) -> tuple[float, int]:
    """The log-likelihood (nats) of each fold's readings under the map the EM builds from the
    other readings at ``poses`` (its fitted answer model with it), summed over the folds, and
    the held-out readings it counts (``ForwardOptions.pose_choice="held-out"``): a surface a
    map puts to catch its own readings' ranges is charged where the held-out ones do not
    meet it."""
    default, per_reading, models = sonar
    rs, ts = readings
    physics = options.physics()
    grid = np.array([spec.origin[0], spec.origin[1], spec.resolution])
    total, count = 0.0, 0
    for fold in folds:
        train = ~fold
        fit = _em(
            spec,
            (
                default,
                None
                if per_reading is None
                else [m for m, t in zip(per_reading, train, strict=True) if t],
                [m for m, t in zip(models, train, strict=True) if t],
            ),
            (poses[0][train], poses[1][train], poses[2][train]),
            (rs[train], None if ts is None else ts[train]),
            options,
            None,
        )
        params, _ = _reading_rows(
            (poses[0][fold], poses[1][fold], poses[2][fold], rs[fold]),
            [m for m, f in zip(models, fold, strict=True) if f],
        )
        if not params.shape[0]:
            continue
        state = kernels.cell_state(fit.p, fit.orient, fit.answer, _likely_orientation(fit.orient))
        acc = kernels.empty_accumulators(
            options.orientations,
            spec.shape,
            grouped=options.redundancy != "independent",
            facing=options.answer_falloff and options.visibility,
        )
        kernels.e_step(params, state, grid, (fit.answer, physics), acc)
        total += float(acc.loglik.sum())
        count += int(params.shape[0])
    return total, count


def _sweep_folds(
    poses: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]],
) -> list[NDArray[np.bool_]]:
    """The readings of the even and of the odd sweeps (:func:`respgrid.forward.rcd.sweeps`
    at the logged poses); readings outside every sweep are in neither."""
    groups = sweeps(*poses)
    folds = [np.zeros(poses[0].size, dtype=bool) for _ in range(2)]
    for k, index in enumerate(groups):
        folds[k % 2][index] = True
    return folds


def _choose_poses(
    spec: GridSpec,
    sonar: tuple[SonarModel, Sequence[SonarModel] | None, Sequence[SonarModel]],
    candidates: tuple[
        tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]],
        tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]],
        PoseCorrection,
    ],
    readings: tuple[NDArray[np.float64], NDArray[np.float64] | None],
    options: ForwardOptions,
    progress: Callable[[int, int], None] | None,
) -> tuple[_Fit, PoseCorrection, PoseChoice | None]:
    """The EM at the logged poses and at the graph's correction (the likelihood-ratio test
    left out), and the one that explains the readings better after as many EM iterations:
    the corrected poses win when the log-likelihood of the E-step of the last iteration both
    EMs ran exceeds the logged poses' by more than ``options.pose_penalty`` times the gain a
    fit of the graph to noise would make (``ForwardOptions.pose_choice``). Returns the
    winner, the correction as the report states it (``kept``: the corrected poses were
    chosen) and the choice (``None``: the graph found nothing to correct, one EM)."""
    logged, corrected, fix = candidates
    test_kept = fix.kept
    if not fix.kept:
        corrected, fix = _corrected_poses(
            logged,
            readings[0],
            sonar[2],
            replace(graph_options(options.pose_graph), test_level=0.0),
        )
    if not fix.shift.size or not np.any(fix.shift):
        return _em(spec, sonar, logged, readings, options, progress), fix, None
    if options.pose_choice == "held-out":
        folds = _sweep_folds(logged)
        logged_ll, used = _held_out(spec, sonar, logged, readings, folds, options)
        corrected_ll, _ = _held_out(spec, sonar, corrected, readings, folds, options)
        keep = corrected_ll - logged_ll > options.pose_penalty * fix.noise_gain
        choice = PoseChoice(logged_ll / max(used, 1), corrected_ll / max(used, 1), test_kept, 0)
        if keep:
            return (
                _em(spec, sonar, corrected, readings, options, progress),
                fix._replace(kept=True),
                choice,
            )
        return (
            _em(spec, sonar, logged, readings, options, progress),
            _as_logged(fix, logged),
            choice,
        )
    at_logged = _em(spec, sonar, logged, readings, options, None)
    at_corrected = _em(spec, sonar, corrected, readings, options, progress)
    # like with like: the log-likelihood after as many EM updates at either (the E-step of
    # the iteration both reached; the EM that ran longer had kept gaining)
    both = min(len(at_logged.history), len(at_corrected.history))
    logged_ll, corrected_ll = at_logged.history[both - 1], at_corrected.history[both - 1]
    keep = corrected_ll - logged_ll > options.pose_penalty * fix.noise_gain
    used = max(at_logged.used, 1)
    choice = PoseChoice(logged_ll / used, corrected_ll / used, test_kept, both)
    if keep:
        return at_corrected, fix._replace(kept=True), choice
    return at_logged, _as_logged(fix, logged), choice


def _as_logged(
    fix: PoseCorrection,
    logged: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]],
) -> PoseCorrection:
    """The correction as the report states it when the logged poses were chosen: those
    poses, no shift, not kept (its landmarks and gains as the graph found them)."""
    zero = np.zeros_like(fix.shift)
    return fix._replace(x=logged[0], y=logged[1], theta=logged[2], shift=zero, kept=False)


def forward_map(
    spec: GridSpec,
    sonar: SonarModel | Sequence[SonarModel] | None,
    x: ArrayLike,
    y: ArrayLike,
    theta: ArrayLike,
    r: ArrayLike,
    *,
    t: ArrayLike | None = None,
    seed: int = 0,
    options: ForwardOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ForwardMap:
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
    logged = (xs, ys, ths)
    sonars = (default, per_reading, models)
    fix = None
    chosen: PoseChoice | None = None
    if options.poses and count:
        corrected, fix = _corrected_poses(logged, rs, models, graph_options(options.pose_graph))
        if options.pose_choice == "test" or (options.pose_choice == "rejected" and fix.kept):
            fit = _em(spec, sonars, corrected, (rs, ts), options, progress)
        else:
            fit, fix, chosen = _choose_poses(
                spec, sonars, (logged, corrected, fix), (rs, ts), options, progress
            )
    else:
        fit = _em(spec, sonars, logged, (rs, ts), options, progress)
    xs, ys, ths = fit.poses
    p, orient, answer, swept = fit.p, fit.orient, fit.answer, fit.swept
    history, iterations, converged, seen_bits = (
        fit.history,
        fit.iterations,
        fit.converged,
        fit.seen_bits,
    )
    k = options.orientations
    posterior: NDArray[np.float64] | None = None  # the EM's map, kept beside the fused one
    moved = 0
    if options.fuse != "none" and options.fuse_weight > 0.0:
        posterior = p
        other = ResponseGrid(spec, default, options.fuse, options.fuse_directions, coverage=False)
        other.update_many(xs, ys, ths, rs, t=ts, sonar=per_reading)
        p = rank_fuse(posterior, other.occupancy(), seen_bits > 0, float(options.fuse_weight))
        moved = int(np.count_nonzero(p != posterior))
    report = FitReport(
        iterations=iterations,
        converged=converged,
        log_likelihood=tuple(history),
        critical_angle=answer.gamma_bins * math.pi / k,
        rho_hi=answer.rho_hi,
        rho_lo=answer.rho_lo,
        rho_omni=answer.rho_omni,
        critical_angle_from="em" if swept is None else "sweeps",
        falloff=answer.falloff,
        pose_landmarks=0 if fix is None else fix.landmarks,
        pose_shift=0.0
        if fix is None or not fix.shift.size
        else float(np.hypot(fix.shift[:, 0], fix.shift[:, 1]).max()),
        pose_turn=0.0
        if fix is None or not fix.shift.size
        else float(np.abs(fix.shift[:, 2]).max()),
        pose_kept=True if fix is None else fix.kept,
        pose_gain=0.0 if fix is None else fix.gain,
        pose_noise=0.0 if fix is None else fix.noise_gain,
        pose_chosen_by="test"
        if chosen is None
        else ("held-out" if options.pose_choice == "held-out" else "likelihood"),
        pose_test_kept=(True if fix is None else fix.kept) if chosen is None else chosen.test_kept,
        pose_loglik_logged=0.0 if chosen is None else chosen.logged,
        pose_loglik_corrected=0.0 if chosen is None else chosen.corrected,
        pose_loglik_iteration=0 if chosen is None else chosen.iteration,
        fused="" if posterior is None else f"{options.fuse} n={options.fuse_directions}",
        fuse_weight=0.0 if posterior is None else float(options.fuse_weight),
        fuse_moved=moved,
    )
    assert COVERAGE_BINS == 8  # one uint8 of coverage bits per cell
    return ForwardMap(
        spec=spec,
        sonar=default,
        probability=p,
        posterior=posterior,
        orientation=orient,
        seen_bits=seen_bits,
        report=report,
        counts=(fit.used, fit.skipped),
        seed=int(seed),
        options=options,
    )
