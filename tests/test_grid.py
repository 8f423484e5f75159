import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from respgrid import ConfigError, GridSpec, bin_centres, direction_bin, wrap_angle


def test_from_bounds_covers_bounds_without_spare_cell() -> None:
    spec = GridSpec.from_bounds(0.0, 0.0, 1.0, 0.5, resolution=0.1)
    assert spec.shape == (5, 10)
    assert spec.origin == (0.0, 0.0)
    # 1.0 / 0.1 is 10.000000000000002 in floating point: the 1e-9 keeps it at 10 cells.
    assert GridSpec.from_bounds(-1.0, -2.0, 0.05, 0.0, resolution=0.1).shape == (20, 11)
    assert spec.bounds == (0.0, 0.0, 1.0, 0.5)


def test_to_cell_floors_and_returns_outside_indices() -> None:
    spec = GridSpec(resolution=0.5, shape=(2, 3), origin=(1.0, -1.0))
    assert spec.to_cell(1.0, -1.0) == (0, 0)
    assert spec.to_cell(2.49, -0.01) == (1, 2)
    assert spec.to_cell(0.9, -1.1) == (-1, -1)
    assert spec.to_cell(10.0, 10.0) == (22, 18)
    assert not spec.contains(22, 18)
    assert spec.contains(1, 2)
    rows, cols = spec.to_cell(np.array([1.2, 2.7]), np.array([-0.9, -0.2]))
    assert rows.tolist() == [0, 1]
    assert cols.tolist() == [0, 3]
    assert spec.contains(rows, cols).tolist() == [True, False]


def test_to_world_gives_cell_centres_row_zero_lowest_y() -> None:
    spec = GridSpec(resolution=0.5, shape=(2, 3), origin=(1.0, -1.0))
    assert spec.to_world(0, 0) == (1.25, -0.75)
    assert spec.to_world(1, 2) == (2.25, -0.25)
    x, y = spec.cell_centres()
    assert x.shape == (2, 3)
    assert y[1, 0] > y[0, 0]


@given(
    st.floats(-50, 50),
    st.floats(-50, 50),
    st.floats(0.01, 1.0),
    st.integers(0, 200),
    st.integers(0, 200),
)
def test_cell_centre_round_trip(ox: float, oy: float, res: float, row: int, col: int) -> None:
    spec = GridSpec(resolution=res, shape=(201, 201), origin=(ox, oy))
    x, y = spec.to_world(row, col)
    assert spec.to_cell(x, y) == (row, col)


def test_spec_dict_round_trip() -> None:
    spec = GridSpec(resolution=0.04, shape=(3, 4), origin=(-1.5, 2.0))
    assert GridSpec.from_dict(spec.to_dict()) == spec


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"resolution": 0.0, "shape": (2, 2)},
            r"resolution must be a finite length > 0 m \(got 0.0\)",
        ),
        ({"resolution": math.nan, "shape": (2, 2)}, "resolution must be"),
        ({"resolution": 0.1, "shape": (0, 2)}, r"shape must be \(rows, cols\) with each >= 1"),
        (
            {"resolution": 0.1, "shape": (2, 2), "origin": (math.inf, 0.0)},
            "origin must be a finite",
        ),
    ],
)
def test_spec_validation(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        GridSpec(**kwargs)  # type: ignore[arg-type]


def test_from_bounds_validation() -> None:
    with pytest.raises(ConfigError, match="xmax > xmin"):
        GridSpec.from_bounds(1.0, 0.0, 1.0, 1.0, resolution=0.1)
    with pytest.raises(ConfigError, match="bounds must be finite"):
        GridSpec.from_bounds(0.0, 0.0, math.inf, 1.0, resolution=0.1)
    with pytest.raises(ConfigError, match="resolution must be"):
        GridSpec.from_bounds(0.0, 0.0, 1.0, 1.0, resolution=-0.1)
    with pytest.raises(ConfigError, match="invalid grid description"):
        GridSpec.from_dict({"resolution": 0.1})


def test_direction_bin_edges_and_wrapping() -> None:
    assert direction_bin(0.0, 8) == 0
    assert direction_bin(math.radians(44.999), 8) == 0
    assert direction_bin(math.radians(45.0), 8) == 1
    assert direction_bin(-1e-12, 8) == 0  # wraps to 2pi - eps, then the nudge makes it bin 0
    assert direction_bin(-math.radians(1.0), 8) == 7
    assert direction_bin(math.radians(360.0 + 90.0), 4) == 1
    assert direction_bin(123.0, 1) == 0
    # The rotating head's 7.5 degree steps: every third step is a 22.5 degree bin edge.
    steps = np.radians(np.arange(48) * 7.5)
    assert direction_bin(steps, 16).tolist() == [k // 3 for k in range(48)]
    assert direction_bin(steps - 2 * np.pi, 16).tolist() == [k // 3 for k in range(48)]


def test_direction_bin_validation() -> None:
    with pytest.raises(ConfigError, match=r"directions must be >= 1 \(got 0\)"):
        direction_bin(0.0, 0)
    with pytest.raises(ConfigError, match="directions must be >= 1"):
        bin_centres(0)


@given(st.floats(-1e3, 1e3), st.integers(1, 64))
def test_direction_bin_contains_angle(theta: float, n: int) -> None:
    b = direction_bin(theta, n)
    assert 0 <= b < n
    width = 2 * math.pi / n
    wrapped = float(wrap_angle(theta))
    assert b * width - 1e-6 <= wrapped < (b + 1) * width + 1e-6 or (
        b == 0 and wrapped > 2 * math.pi - 1e-6
    )


def test_bin_centres_land_in_their_bins() -> None:
    for n in (1, 2, 8, 16, 33):
        assert direction_bin(bin_centres(n), n).tolist() == list(range(n))
