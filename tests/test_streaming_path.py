"""The scalar paths a streaming ``update`` takes give exactly what the batch paths give."""

from __future__ import annotations

import math

import numpy as np
import pytest

from respgrid.core.grid import direction_bin


@pytest.mark.parametrize("n", [1, 2, 7, 8, 16, 48])
def test_scalar_direction_bin_equals_the_array_path(n: int) -> None:
    rng = np.random.default_rng(n)
    edges = np.arange(-3 * n, 3 * n + 1) * (2.0 * math.pi / n)
    steps = np.radians(np.arange(-720.0, 720.0, 7.5))
    angles = np.concatenate([
        edges, np.nextafter(edges, np.inf), np.nextafter(edges, -np.inf), steps,
        rng.uniform(-50.0, 50.0, 500), [-1e-300, -1e-12, 0.0, -0.0, 1e-12, 2 * math.pi, 1e6],
    ])  # fmt: skip
    batch = direction_bin(angles, n)
    scalar = [direction_bin(float(a), n) for a in angles]
    assert all(isinstance(b, int) for b in scalar)
    np.testing.assert_array_equal(np.array(scalar), batch)
