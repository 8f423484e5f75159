"""Preparing readings for the kernels: the sonar model resolved per grid, and a batch's
parameter rows.

The reading half of :class:`~respgrid.ResponseGrid`, kept apart so that
``mapper.py`` holds the updates and the results. :class:`ReadingParameters` resolves a
:class:`~respgrid.core.sonar.SonarModel` into the constants the kernels use (once per model and
grid) and fills the parameter rows of a batch through
:func:`respgrid.fusion.kernels.fill_params`; ``update_many`` feeds it pieces of
:data:`BATCH_READINGS` readings through a per-thread buffer (:func:`scratch_buffer`).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from respgrid.core.grid import GridSpec
from respgrid.core.sonar import NoEchoPolicy, SonarModel
from respgrid.errors import ConfigError
from respgrid.fusion import FusionRule, forgetting, kernels

__all__ = ["BATCH_READINGS", "ReadingParameters", "Resolved", "scratch_buffer"]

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
    """A sonar model's constants for one grid (metres, radians, the rule's front value)."""

    half: float
    rmin: float
    rmax: float
    tol: float
    alpha: float
    cap: float
    d_front: float
    ignore_no_echo: bool


class ReadingParameters:
    """Mixin of :class:`~respgrid.ResponseGrid`: sonar models resolved, batches packed.

    It relies on the grid's settings, declared here for the type checker.
    """

    _rule: FusionRule
    _spec: GridSpec
    _sonar: SonarModel
    _n: int
    _bounds: NDArray[np.float64]
    _half_life: float | None
    _resolved_cache: dict[SonarModel, Resolved]

    def _resolve(self, sonar: SonarModel) -> Resolved:
        cached = self._resolved_cache.get(sonar)
        if cached is not None:
            return cached
        res = self._spec.resolution
        d_front = self._rule.front_delta(sonar)
        resolved = Resolved(
            half=0.5 * sonar.beam_width, rmin=sonar.min_range, rmax=sonar.max_range,
            tol=sonar.tol_for(res), alpha=sonar.alpha_for(res), cap=sonar.echo_cap,
            d_front=d_front, ignore_no_echo=sonar.no_echo == NoEchoPolicy.IGNORE.value,
        )  # fmt: skip
        self._resolved_cache[sonar] = resolved
        return resolved

    def _arc_delta(self, p_echo: NDArray[np.float64]) -> NDArray[np.float64]:
        return self._rule.arc_delta(p_echo)

    def _batch_params(
        self, xs: NDArray[np.float64], ys: NDArray[np.float64], ths: NDArray[np.float64],
        rs: NDArray[np.float64], sonar: SonarModel | Sequence[SonarModel] | None,
        ts: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float64]:  # fmt: skip
        """Kernel parameters (see ``kernels.PARAM_COLUMNS``) of the readings to apply."""
        return self._batch(xs, ys, ths, rs, sonar, ts, None)[0]

    def _batch(
        self, xs: NDArray[np.float64], ys: NDArray[np.float64], ths: NDArray[np.float64],
        rs: NDArray[np.float64], sonar: SonarModel | Sequence[SonarModel] | None,
        ts: NDArray[np.float64] | None, scratch: NDArray[np.float64] | None,
    ) -> tuple[NDArray[np.float64], int]:  # fmt: skip
        """``(params, clipped)``: the kernel parameters of the readings to apply and how
        many of their cones reach beyond the grid.

        With forgetting, a last column holds each reading's time
        (``forgetting.FORGETTING_COLUMNS``) and readings without a finite time are dropped.
        ``params`` live in the flat ``scratch`` when it is large enough
        (they are overwritten by the next batch), else a new array.
        """
        count = xs.shape[0]
        forget = self._half_life is not None and ts is not None
        width = len(forgetting.FORGETTING_COLUMNS) if forget else len(kernels.PARAM_COLUMNS)
        groups = self._models_for(sonar, count)
        models = np.empty((len(groups), len(kernels.MODEL_COLUMNS)), dtype=np.float64)
        model_of = np.empty(0 if len(groups) == 1 else count, dtype=np.int64)
        arc = np.empty(count, dtype=np.float64)
        for m, (model, idx) in enumerate(groups):
            p = self._resolve(model)
            models[m] = (
                p.half, p.rmin, p.rmax, p.tol, p.d_front, float(p.ignore_no_echo),
                math.cos(p.half), math.sin(p.half),
            )  # fmt: skip
            if model_of.shape[0]:
                model_of[idx] = m
            # The arc delta in numpy (the rule's own function, as update() computes it);
            # readings without an echo or not kept ignore it.
            rr = rs[idx]
            echo = (rr > 0.0) & (rr < p.rmax)
            safe_r = np.where(echo, rr, 1.0)
            with np.errstate(invalid="ignore"):
                arc[idx] = self._arc_delta(np.minimum(p.alpha / safe_r, p.cap))
        if scratch is not None and scratch.shape[0] >= count * width:
            params = scratch[: count * width].reshape(count, width)  # C-contiguous
        else:
            params = np.empty((count, width), dtype=np.float64)
        times = ts if forget and ts is not None else np.empty(0, dtype=np.float64)
        fill = (
            kernels.fill_params_parallel
            if count >= _PARALLEL_FILL_MIN_READINGS and numba.get_num_threads() > 1
            else kernels.fill_params
        )
        kept, clipped = fill(
            (xs, ys, ths, rs, times), arc, (models, model_of), (self._n, self._bounds), params
        )  # fmt: skip
        return params[:kept], clipped

    def _models_for(
        self, sonar: SonarModel | Sequence[SonarModel] | None, count: int
    ) -> list[tuple[SonarModel, NDArray[np.intp] | slice]]:
        if sonar is None:
            return [(self._sonar, slice(None))]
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
