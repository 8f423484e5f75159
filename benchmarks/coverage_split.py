"""Bayes's coverage bits by a split batch: measured, not shipped (docs/performance.md).

Issue 17 asks for the default grid (coverage on) at 0.9x the same grid without coverage;
Bayes reads 0.86-0.91. The idea measured here: a reading whose cone lies, in its direction
bin, inside blocks of cells whose coverage bits are all set already sets no new bit, so it
can run in the variant compiled without coverage; the bits are an OR (which call sets them
does not matter) while the float32 values' order does, so a batch is split into consecutive
runs, the no-coverage variant for runs of such readings and the coverage variant for the
rest, in order. The maps stay the same bit for bit (checked before timing).

The test per reading is conservative: per bin, a block of ``--block`` x ``--block`` cells is
saturated when all its cells' bits of that bin are set (refreshed before every chunk of
``--chunk`` readings; bits only get set, so a saturated block stays so and only the others
are looked at); a reading runs without coverage when every block meeting its cone's
bounding box (the sensor, both edge ends and any axis direction inside the beam at the
outer radius, one cell of margin) is saturated in its bin, counted by 2D prefix sums. Plain
runs shorter than ``--shortest`` readings go to the coverage variant (a switch between the
two compiled walks costs more than a short run saves). The runs are walked by one compiled
loop (:func:`run_split`) that calls the two update entries, so a run costs no Python call.

Printed: per configuration the share of readings that ran without coverage, the number of
runs and whether the state equals ``update_many``'s; then, contenders taking turns in one
process (one numba thread, processor time, W2 of ``benchmarks/pairs.py``, packing
included), each median time, its ratio to ``update_many`` with coverage and the coverage
speed ratio (the time without coverage / this), quartiles in brackets; ``on again`` is an
A/A pair::

    NUMBA_CACHE_DIR=$(mktemp -d) PYTHONPATH=src python benchmarks/coverage_split.py --rounds 11
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable
from typing import Any

os.environ.setdefault("RESPGRID_NUMPY_KERNELS", "never")  # read at the first kernel call

import numba
import numpy as np
from numpy.typing import NDArray

import respgrid
from pairs import fresh_grid, state_of, w2_readings
from respgrid.core.params import BIN, COS_A, COS_B, R_OUTER, SIN_A, SIN_B, X, Y
from respgrid.fusion import kernels
from respgrid.mapping import batching


@numba.njit(cache=False)
def refresh(
    coverage: NDArray[np.uint8],
    directions: int,
    block: int,
    saturated: NDArray[np.bool_],
    prefix: NDArray[np.int32],
) -> None:
    """Recheck the blocks not yet ``saturated`` (``(directions, block rows, block cols)``)
    against the bits, then ``prefix[b, i, j]``: unsaturated blocks of bin ``b`` above-left."""
    rows, cols = coverage.shape[1], coverage.shape[2]
    for b in range(directions):
        byte = b >> 3
        bit = np.uint8(1 << (b & 7))
        for i in range(saturated.shape[1]):
            run = 0
            for j in range(saturated.shape[2]):
                if not saturated[b, i, j]:
                    full = True
                    for r in range(i * block, min(rows, (i + 1) * block)):
                        for c in range(j * block, min(cols, (j + 1) * block)):
                            if (coverage[byte, r, c] & bit) == 0:
                                full = False
                                break
                        if not full:
                            break
                    saturated[b, i, j] = full
                run += 0 if saturated[b, i, j] else 1
                prefix[b, i + 1, j + 1] = prefix[b, i, j + 1] + run


@numba.njit(cache=False)
def covered(
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    block: int,
    prefix: NDArray[np.int32],
    out: NDArray[np.bool_],
) -> None:
    """``out[i]``: every block meeting reading ``i``'s cone's bounding box is saturated."""
    rows, cols = (prefix.shape[1] - 1) * block, (prefix.shape[2] - 1) * block
    ox, oy, ir = grid[0], grid[1], 1.0 / grid[2]
    for i in range(params.shape[0]):
        x, y, r = params[i, X], params[i, Y], params[i, R_OUTER]
        ca, sa, cb, sb = params[i, COS_A], params[i, SIN_A], params[i, COS_B], params[i, SIN_B]
        xmin, xmax = min(x, x + r * ca, x + r * cb), max(x, x + r * ca, x + r * cb)
        ymin, ymax = min(y, y + r * sa, y + r * sb), max(y, y + r * sa, y + r * sb)
        # The beam (from edge b counter-clockwise to edge a, under pi) holds the axis
        # direction d when cross(b, d) >= 0 and cross(d, a) >= 0.
        if sb <= 0.0 and sa >= 0.0:
            xmax = x + r
        if cb >= 0.0 and ca <= 0.0:
            ymax = y + r
        if sb >= 0.0 and sa <= 0.0:
            xmin = x - r
        if cb <= 0.0 and ca >= 0.0:
            ymin = y - r
        c0 = max(0, min(cols - 1, int(np.floor((xmin - ox) * ir - 0.5)) - 1)) // block
        c1 = max(0, min(cols - 1, int(np.ceil((xmax - ox) * ir - 0.5)) + 1)) // block
        r0 = max(0, min(rows - 1, int(np.floor((ymin - oy) * ir - 0.5)) - 1)) // block
        r1 = max(0, min(rows - 1, int(np.ceil((ymax - oy) * ir - 0.5)) + 1)) // block
        b = int(params[i, BIN])
        unsaturated = (
            prefix[b, r1 + 1, c1 + 1]
            - prefix[b, r0, c1 + 1]
            - prefix[b, r1 + 1, c0]
            + prefix[b, r0, c0]
        )
        out[i] = unsaturated == 0


@numba.njit(cache=False)
def merge_short(plain: NDArray[np.bool_], shortest: int) -> None:
    """Plain runs shorter than ``shortest`` readings go to the coverage variant."""
    n = plain.shape[0]
    a = 0
    while a < n:
        e = a + 1
        while e < n and plain[e] == plain[a]:
            e += 1
        if plain[a] and e - a < shortest:
            plain[a:e] = False
        a = e


@numba.njit(cache=False)
def run_split(
    without: Callable[..., None],
    with_bits: Callable[..., None],
    job: tuple[int, int, int],
    params: NDArray[np.float64],
    plain: NDArray[np.bool_],
    grid: NDArray[np.float64],
    state: tuple[NDArray[np.float32], NDArray[np.float32]],
    layers: tuple[NDArray[np.uint8], NDArray[np.uint32]],
) -> None:
    """The runs of ``params`` in order: ``without`` (the entry compiled without coverage)
    where ``plain``, else ``with_bits``."""
    n = params.shape[0]
    a = 0
    while a < n:
        e = a + 1
        while e < n and plain[e] == plain[a]:
            e += 1
        if plain[a]:
            without(job, params[a:e], grid, state, layers)
        else:
            with_bits(job, params[a:e], grid, state, layers)
        a = e


class Split:
    """A Bayes grid's batch applied as runs of the two compiled variants."""

    def __init__(self, block: int, chunk: int, shortest: int) -> None:
        self.block, self.chunk, self.shortest = block, chunk, shortest

    def apply(
        self, grid: Any, params: NDArray[np.float64], counts: list[int] | None = None
    ) -> None:
        state, layers = grid._kernel_layers()
        plain_layers = layers._replace(use_coverage=False)
        code, gp = grid.rule.code, grid._grid_params
        calls = [
            kernels.serial_call(code, params[:1], gp, state, lay) for lay in (plain_layers, layers)
        ]
        for call in calls:
            if not call[0].signatures:
                with kernels.compiling_worker():
                    call[0].compile(tuple(numba.typeof(a) for a in call[1]))
        rows, cols = grid.spec.shape
        shape = (grid.directions, -(-rows // self.block), -(-cols // self.block))
        saturated = np.zeros(shape, np.bool_)
        prefix = np.zeros((shape[0], shape[1] + 1, shape[2] + 1), np.int32)
        plain = np.empty(self.chunk, np.bool_)
        job, st, lay = calls[0][1][0], calls[0][1][3], calls[0][1][4]
        for start in range(0, params.shape[0], self.chunk):
            part = params[start : start + self.chunk]
            mine = plain[: part.shape[0]]
            refresh(grid._coverage, grid.directions, self.block, saturated, prefix)
            covered(part, gp, self.block, prefix, mine)
            merge_short(mine, self.shortest)
            if counts is not None:
                counts[0] += int(mine.sum())
                counts[1] += 1 + int(np.count_nonzero(np.diff(mine.astype(np.int8))))
            run_split(calls[0][0], calls[1][0], job, part, mine, gp, st, lay)
        grid._dirty = True


def packed(grid: Any, readings: tuple[NDArray[np.float64], ...]) -> NDArray[np.float64]:
    """The parameter rows of ``readings`` for ``grid`` (as ``update_many`` packs them)."""
    params, _ = batching.pack_batch(grid.packing, batching.BatchReadings(*readings))
    return np.ascontiguousarray(params)


def quartiles(values: list[float]) -> str:
    v = sorted(values)
    return f"{statistics.median(v):.3f} ({v[len(v) // 4]:.3f}-{v[(3 * len(v)) // 4]:.3f})"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=9)
    parser.add_argument("--block", type=int, action="append", help="block side, cells (8)")
    parser.add_argument("--chunk", type=int, default=4096, help="readings per test (4096)")
    parser.add_argument(
        "--shortest", type=int, action="append", help="shortest plain run (1, 8, 16)"
    )
    args = parser.parse_args()
    numba.set_num_threads(1)
    readings = w2_readings(100_000, 10.0)
    splits = [
        Split(block, args.chunk, shortest)
        for block in (args.block or [8])
        for shortest in (args.shortest or [1, 8, 16])
    ]
    reference = fresh_grid(respgrid, ("bayes", True), 10.0)
    reference.update_many(*readings)
    want = state_of(reference)
    for split in splits:
        grid = fresh_grid(respgrid, ("bayes", True), 10.0)
        counts = [0, 0]
        split.apply(grid, packed(grid, readings), counts)
        same = all(np.array_equal(a, b) for a, b in zip(state_of(grid), want, strict=True))
        print(
            f"block {split.block}, chunk {split.chunk}, shortest {split.shortest}: "
            f"{counts[0] / len(readings[0]):.3f} of readings without coverage, "
            f"{counts[1]} runs, state {'EQUAL' if same else 'DIFFERENT'}"
        )
    names = ["on", "off", "on again"] + [f"split {s.block}/{s.chunk}/{s.shortest}" for s in splits]
    times: dict[str, list[float]] = {name: [] for name in names}
    order = np.random.default_rng()
    for _ in range(args.rounds):
        for j in order.permutation(len(names)):
            name = names[j]
            grid = fresh_grid(respgrid, ("bayes", name != "off"), 10.0)
            start = time.thread_time()
            if j < 3:
                grid.update_many(*readings)
            else:
                splits[j - 3].apply(grid, packed(grid, readings))
            times[name].append(time.thread_time() - start)
    print(f"load {os.getloadavg()[0]:.2f}, {args.rounds} rounds, one numba thread")
    for name in names:
        mine = times[name]
        to_on = [a / b for a, b in zip(mine, times["on"], strict=True)]
        speed = [b / a for a, b in zip(mine, times["off"], strict=True)]
        print(
            f"{name:>18} median {statistics.median(mine) * 1e3:7.1f} ms  / on {quartiles(to_on)}"
            f"  off / this {quartiles(speed)}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
