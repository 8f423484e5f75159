"""Which code runs a kernel call: the compiled kernel or, on a cold start, its numpy twin.

Tiered as a JIT is. An entry of :mod:`respgrid.fusion.kernels` (an update variant, the
packing, ``count_beyond``, the single update's packing) that is compiled in this process or
in numba's on-disk cache runs compiled, loading from the cache if need be (0.1-0.3 s). One
that is neither would compile for seconds (about 8 s of CPU for an update variant), so it
serves its first readings in this process with :mod:`respgrid.fusion.numpy_path`, which
gives the same state bit for bit, and compiles once the readings it has served would pass
a budget worth about one compile (:data:`BUDGETS`). A first ``respgrid build`` of a small
log then compiles nothing; a large build, a long live run or the demo's many builds compile
after their first readings, as before, and every later process loads what they compiled.
Nothing is compiled in the background, and ``import respgrid`` compiles nothing.

The setting ``RESPGRID_NUMPY_KERNELS`` (read at the first kernel call) or
:func:`set_numpy_kernels` chooses:

- ``auto`` (the default): as above;
- ``never``: the compiled kernels always, compiling on first use (respgrid before 0.2; the
  tests of the kernels and the benchmarks use it);
- ``always``: the numpy twin for every call it covers, however large (100 times slower; for
  checking it against the compiled kernels).

Forgetting (``half_life``) always runs compiled: its kernel has no numpy twin.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numba
import numpy as np
from numba.core.compiler_lock import global_compiler_lock
from numpy.typing import NDArray

from respgrid.errors import ConfigError
from respgrid.fusion import kernels, numpy_path

__all__ = [
    "BUDGETS",
    "ENV_VAR",
    "MODES",
    "apply_parallel",
    "apply_serial",
    "count_beyond",
    "fill_params",
    "numpy_kernels",
    "numpy_kernels_mode",
    "pack_one",
    "reset",
    "set_numpy_kernels",
]

ENV_VAR = "RESPGRID_NUMPY_KERNELS"
MODES = ("auto", "never", "always")

# What an entry serves in numpy per process before it compiles: readings (calls for
# count_beyond and pack_one), a fraction of one compile's worth of numpy time
# (docs/performance.md, "Cold start"). An update variant compiles in 5-9 s of CPU and its
# numpy twin takes about 0.06 ms per W1 reading: 16,384 readings (a piece of update_many)
# cost about 1 s. The packing compiles in about 1 s against 0.6 us per reading in numpy;
# count_beyond in 0.2 s against 0.05 ms per call.
BUDGETS = {
    "update": 16384,
    "packing": 262144,
    "count_beyond": 1024,
    "pack_one": 16384,
}


@dataclass(slots=True)
class _Entry:
    """What this process knows of one compiled entry."""

    ready: bool = False  # compiled or loaded: run it (and its id in _READY)
    probed: bool = False  # numba's cache was asked (once)
    served: int = 0  # readings the numpy twin served in its place


_READY: set[int] = set()  # ids of the entries found compiled (or loaded)


class _Setting:
    """The setting and, for the callers' fast test, what it lets run compiled unasked:
    ``every`` entry (``never``) or those in ``fast`` (``auto``: the ready ones)."""

    mode: str | None = None  # None: not read from the environment yet
    every: bool = False
    fast: set[int] | frozenset[int] = frozenset()

    def set(self, mode: str | None) -> None:
        self.mode = mode
        self.every = mode == "never"
        self.fast = _READY if mode == "auto" else frozenset()


_SETTING = _Setting()
_ENTRIES: dict[int, _Entry] = {}
_LOCK = threading.Lock()


def numpy_kernels_mode() -> str:
    """The setting in force: ``"auto"``, ``"never"`` or ``"always"``.

    Raises
    ------
    ConfigError
        ``RESPGRID_NUMPY_KERNELS`` holds another value.
    """
    mode = _SETTING.mode
    if mode is None:
        mode = _checked(os.environ.get(ENV_VAR, "auto"), f"the environment variable {ENV_VAR}")
        _SETTING.set(mode)
    return mode


def _checked(mode: str, what: str) -> str:
    if mode not in MODES:
        raise ConfigError(f"{what} must be one of {', '.join(MODES)} (got {mode!r})")
    return mode


def set_numpy_kernels(mode: str) -> None:
    """Set the choice between compiled kernels and their numpy twin for this process:
    ``"auto"``, ``"never"`` or ``"always"`` (see the module's docstring).

    Raises
    ------
    ConfigError
        Another value.

    Examples
    --------
    >>> previous = numpy_kernels_mode()
    >>> set_numpy_kernels("never")
    >>> numpy_kernels_mode()
    'never'
    >>> set_numpy_kernels(previous)
    """
    _SETTING.set(_checked(mode, "the numpy kernels setting"))


@contextlib.contextmanager
def numpy_kernels(mode: str) -> Iterator[None]:
    """:func:`set_numpy_kernels` inside a ``with`` block, the previous setting restored after."""
    previous = numpy_kernels_mode()
    set_numpy_kernels(mode)
    try:
        yield
    finally:
        _SETTING.set(previous)


def reset() -> None:
    """Forget the setting (read from the environment again), what the numpy twin has
    served and which entries were found compiled: as in a new process, except for what
    numba has compiled meanwhile."""
    with _LOCK:
        _ENTRIES.clear()
        _READY.clear()
        _SETTING.set(None)


def _load_cached(entry: Callable[..., object], args: tuple[object, ...]) -> bool:
    """Load ``entry``'s machine code for ``args`` from numba's cache; whether it was there.

    What ``numba.core.dispatcher.Dispatcher.compile`` does before it compiles. An entry that
    does not look like numba 0.5x-0.6x's dispatcher is taken as loaded: it then runs as
    ``never`` runs it (compiled on first use), never through a slower path unasked.
    """
    try:
        types = tuple(numba.typeof(a) for a in args)  # type: ignore[no-untyped-call]
        with global_compiler_lock:
            overloads = entry.overloads  # type: ignore[attr-defined]
            if types in overloads:
                return True
            ctx = entry.targetctx  # type: ignore[attr-defined]
            cres = entry._cache.load_overload(types, ctx)  # type: ignore[attr-defined]
            if cres is None:
                return False
            if not cres.objectmode:
                ctx.insert_user_function(cres.entry_point, cres.fndesc, [cres.library])
            entry.add_overload(cres)  # type: ignore[attr-defined]
            return True
    except AttributeError:
        return True


def compiled(entry: Callable[..., object], args: tuple[object, ...], count: int, kind: str) -> bool:
    """Whether a call of ``entry`` on ``args`` runs compiled; False counts ``count`` (its
    readings, or 1 for a call) against the entry's budget ``BUDGETS[kind]``: the numpy twin
    runs. An update entry whose sibling (the same variant on one thread or on two,
    :func:`respgrid.fusion.kernels.sibling`) is compiled in this process compiles at once:
    its worker is compiled already."""
    if _SETTING.every or id(entry) in _SETTING.fast:
        return True  # the callers test this first themselves: every call once it is known
    mode = numpy_kernels_mode()
    if mode == "never":
        return True
    if mode == "always":
        return False
    state = _ENTRIES.get(id(entry))
    if state is None:
        with _LOCK:
            state = _ENTRIES.setdefault(id(entry), _Entry())
    if state.ready:
        return True
    other = kernels.sibling(entry) if kind == "update" else None
    if entry.signatures or (other is not None and other.signatures):  # type: ignore[attr-defined]
        return _ready(entry, state)
    if not state.probed:
        state.probed = True
        if _load_cached(entry, args):
            return _ready(entry, state)
    if state.served + count <= BUDGETS[kind]:
        state.served += count
        return False
    return _ready(entry, state)  # compiled by the call


def _ready(entry: Callable[..., object], state: _Entry) -> bool:
    state.ready = True
    _READY.add(id(entry))
    return True


def apply_serial(
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state: kernels.State,
    layers: kernels.Layers,
) -> None:
    """:func:`respgrid.fusion.kernels.apply_serial`, or its numpy twin on a cold start."""
    call = kernels.serial_call(method, params, grid, state, layers)
    fast = _SETTING.every or id(call[0]) in _SETTING.fast
    if fast or compiled(call[0], call[1], params.shape[0], "update"):
        kernels.run(call)
    else:
        numpy_path.apply_rows(method, params, grid, state, layers)


def apply_parallel(
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state: kernels.State,
    layers: kernels.Layers,
    threads: kernels.Threads,
) -> None:
    """:func:`respgrid.fusion.kernels.apply_parallel`, or the numpy twin (one thread: the
    state does not depend on the threads) on a cold start."""
    call = kernels.parallel_call(method, params, grid, state, layers, threads)
    if compiled(call[0], call[1], params.shape[0], "update"):
        kernels.run(call)
    else:
        numpy_path.apply_rows(method, params, grid, state, layers)


def fill_params(
    readings: kernels.ReadingArrays,
    models: kernels.Models,
    grid: kernels.PackGrid,
    out: NDArray[np.float64],
    parallel: bool,
) -> tuple[int, int]:
    """:func:`respgrid.fusion.kernels.fill_params` (``fill_params_parallel`` if
    ``parallel``), or its numpy twin on a cold start."""
    entry = kernels.fill_params_parallel if parallel else kernels.fill_params
    args = (readings, models, grid, out)
    if compiled(entry, args, readings.x.shape[0], "packing"):
        kept, clipped = entry(*args)
        return int(kept), int(clipped)
    return numpy_path.fill_params(readings, models, grid, out)


def count_beyond(params: NDArray[np.float64], bounds: NDArray[np.float64]) -> int:
    """:func:`respgrid.fusion.kernels.count_beyond`, or its numpy twin on a cold start."""
    if compiled(kernels.count_beyond, (params, bounds), 1, "count_beyond"):
        return int(kernels.count_beyond(params, bounds))
    return numpy_path.count_beyond(params, bounds)


def pack_one(
    x: float,
    y: float,
    theta: float,
    r: float,
    t: float,
    d_arc: float,
    models: NDArray[np.float64],
    directions: int,
    bounds: NDArray[np.float64],
    out: NDArray[np.float64],
) -> tuple[int, bool]:
    """:func:`respgrid.fusion.kernels.pack_one` (floats, as it takes them), or its numpy twin
    on a cold start."""
    if _SETTING.every or id(kernels.pack_one) in _SETTING.fast:
        return kernels.pack_one(x, y, theta, r, t, d_arc, models, directions, bounds, out)
    args = (x, y, theta, r, t, d_arc, models, directions, bounds, out)
    if compiled(kernels.pack_one, args, 1, "pack_one"):
        return kernels.pack_one(*args)
    one = [np.array([v]) for v in (x, y, theta, r, t, d_arc)]
    batch = kernels.ReadingArrays(*one)
    model = kernels.Models(models[:1], np.empty(0, dtype=np.int64))
    forget = out.shape[1] > len(kernels.PARAM_COLUMNS)
    status = int(numpy_path.pack_statuses(batch, model, forget)[0][0])
    if status != kernels.KEPT:
        return status, False
    _, clipped = numpy_path.fill_params(batch, model, kernels.PackGrid(directions, bounds), out)
    return kernels.KEPT, clipped > 0
