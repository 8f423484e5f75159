"""Free-space classification from occupancy and coverage (the paper's section 6)."""

from __future__ import annotations

import math

import pytest

from respgrid import GridSpec, Method, ResponseGrid, SonarModel
from respgrid.errors import ConfigError
from respgrid.fusion import rule_for
from respgrid.mapping.freespace import FreeSpaceThresholds, classify


def test_classes_by_hand() -> None:
    th = FreeSpaceThresholds(occupied=0.6, free=0.4, coverage=0.5)
    occ = [[0.61, 0.6, 0.39, 0.39, 0.4, 0.0]]
    cov = [[0.0, 1.0, 0.5, 0.49, 1.0, 1.0]]
    c = classify(occ, cov, th)
    # 0.61 > 0.6 occupied even unmeasured; 0.6 is not above; 0.39 free only if cov >= 0.5;
    # 0.4 is not below free.
    assert c.occupied.tolist() == [[True, False, False, False, False, False]]
    assert c.free.tolist() == [[False, False, True, False, False, True]]
    assert c.unknown.tolist() == [[False, True, False, True, True, False]]
    total = c.occupied.astype(int) + c.free.astype(int) + c.unknown.astype(int)
    assert (total == 1).all()


def test_method_defaults() -> None:
    assert FreeSpaceThresholds() == FreeSpaceThresholds.for_method("bayes")
    assert FreeSpaceThresholds.for_method("dempster-shafer").free == 0.2
    wta = FreeSpaceThresholds.for_method("winner-take-all", coverage=0.5)
    assert (wta.occupied, wta.free, wta.coverage) == (0.2, 0.05, 0.5)
    with pytest.raises(ConfigError, match=r"method must be one of 'bayes', .* \(got 'elfes'\)"):
        FreeSpaceThresholds.for_method("elfes")
    # The defaults are the rules' own, asked by name or by member.
    for method in Method:
        th = FreeSpaceThresholds.for_method(method)
        rule = rule_for(method)
        assert (th.occupied, th.free) == (rule.occupied_threshold, rule.free_threshold)
        assert th == FreeSpaceThresholds.for_method(method.value)


def test_threshold_validation() -> None:
    with pytest.raises(ConfigError, match=r"threshold free must be a finite number \(got nan\)"):
        FreeSpaceThresholds(free=math.nan)
    with pytest.raises(
        ConfigError, match=r"threshold occupied must be a finite number \(got True\)"
    ):
        FreeSpaceThresholds(occupied=True)
    with pytest.raises(ConfigError, match=r"free \(0.9\) must not exceed occupied \(0.65\)"):
        FreeSpaceThresholds(free=0.9)
    with pytest.raises(ConfigError, match=r"coverage threshold must be in \(0, 1\] \(got 0\)"):
        FreeSpaceThresholds(coverage=0)


def test_shape_check() -> None:
    with pytest.raises(ConfigError, match=r"one shape \(got \(1, 2\) and \(2,\)\)"):
        classify([[0.1, 0.2]], [0.1, 0.2])


@pytest.mark.parametrize("method", ["bayes", "dempster-shafer", "winner-take-all"])
def test_seen_from_two_sides_is_free(method: str) -> None:
    """A wall at x = 3 seen from x = 0.5 in two directions: the space before it becomes free."""
    spec = GridSpec.from_bounds(0.0, 0.0, 4.0, 4.0, resolution=0.1)
    grid = ResponseGrid(spec, SonarModel(max_range=5.0), method=method, directions=8)
    # Both beams pass through (2.0, 2.0), in bins 0 ([0, 45) deg) and 1 ([45, 90) deg).
    b = math.radians(60)
    for _ in range(3):
        grid.update(1.0, 2.0, 0.0, 2.0)
        grid.update(1.0, 2.0 - math.tan(b), b, 2.0 / math.cos(b))
    c = classify(grid.occupancy(), grid.coverage(), FreeSpaceThresholds.for_method(method))
    mid = spec.to_cell(2.03, 2.03)
    never = spec.to_cell(0.05, 3.95)
    assert grid.coverage()[mid] == 0.25
    assert c.free[mid]
    assert c.unknown[never]
    assert c.occupied.any()
