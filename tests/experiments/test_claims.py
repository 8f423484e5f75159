"""Claim C6 measured from the grids' arrays: it holds on real maps and fails without them."""

from __future__ import annotations

from typing import Any, cast

import pytest

from respgrid import GridSpec, ResponseGrid
from respgrid.experiments.claims import c6
from respgrid.experiments.study import MapResult, Variant


def _result(method: str, n: int, bytes_per_cell: int) -> MapResult:
    """The fields C6 reads of a study result (a MapResult needs a simulated run)."""

    class Result:
        variant = Variant(method=method, directions=n)

    result: Any = Result()
    result.bytes_per_cell = bytes_per_cell
    return cast(MapResult, result)


def _measured(method: str, n: int) -> MapResult:
    grid = ResponseGrid(GridSpec(resolution=0.1, shape=(6, 7)), method=method, directions=n)
    return _result(method, n, grid.state_bytes_per_cell)


def test_c6_holds_on_the_bytes_the_grids_allocate() -> None:
    claim = c6([_measured(m, n) for m in ("bayes", "dempster-shafer") for n in (1, 8, 16)])
    assert claim["holds"] is True
    assert "bayes n=8: 36 B (paper 36 B)" in claim["evidence"]
    assert "dempster-shafer n=16: 132 B (paper 132 B)" in claim["evidence"]


def test_c6_fails_without_results() -> None:
    claim = c6([])
    assert claim["holds"] is False
    assert claim["evidence"] == (
        "bayes: no map at n = 1, 8 or 16 to measure; "
        "dempster-shafer: no map at n = 1, 8 or 16 to measure"
    )
    assert c6([_measured("bayes", 8)])["holds"] is False  # Dempster-Shafer not measured


@pytest.mark.parametrize("wrong", [32, 40])
def test_c6_fails_when_the_measurement_differs_from_the_paper(wrong: int) -> None:
    claim = c6([_result("bayes", 8, wrong), _measured("dempster-shafer", 8)])
    assert claim["holds"] is False
    assert f"bayes n=8: {wrong} B (paper 36 B)" in claim["evidence"]


def test_state_bytes_per_cell_is_the_allocated_layers_over_the_cells() -> None:
    spec = GridSpec(resolution=0.1, shape=(6, 7))
    for method, per_bin in (("bayes", 1), ("dempster-shafer", 2), ("winner-take-all", 2)):
        grid = ResponseGrid(spec, method=method, directions=5, coverage=False)
        stored = grid.state_arrays()
        nbytes = sum(stored[name].nbytes for name in grid.rule.stored)
        cached = grid.occupancy().astype("float32").nbytes  # the float32 occupancy cache
        assert grid.state_bytes_per_cell == (nbytes + cached) // spec.size
        assert grid.state_bytes_per_cell == 4 * (per_bin * 5 + 1)
