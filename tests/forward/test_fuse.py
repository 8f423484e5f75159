"""Rank fusion of the forward map's posterior with a response grid (forward/fuse.py).

Expected values are worked by hand in the comments.
"""

from __future__ import annotations

import numpy as np
import pytest

from respgrid.errors import ConfigError
from respgrid.forward.fuse import average_ranks, rank_fuse


def test_average_ranks_share_ties() -> None:
    # sorted: 0.2 (position 0), 0.5 and 0.5 (positions 1 and 2: mean 1.5), 0.9 (position 3)
    got = average_ranks(np.array([0.5, 0.2, 0.9, 0.5]))
    np.testing.assert_array_equal(got, [1.5, 0.0, 3.0, 1.5])


def test_average_ranks_empty() -> None:
    assert average_ranks(np.array([])).shape == (0,)


def test_rank_fuse_by_hand() -> None:
    posterior = np.array([0.9, 0.1, 0.6, 0.3])
    other = np.array([0.0, 1.0, 0.0, 0.5])
    # posterior ranks [3, 0, 2, 1]; other ranks [0.5, 3, 0.5, 2] (the two zeros share 0.5)
    # weight 0.5: scores [1.75, 1.5, 1.25, 1.5]; cells 1 and 3 tie, broken by the posterior
    # (0.1 < 0.3): ascending order 2, 1, 3, 0 takes the sorted values 0.1, 0.3, 0.6, 0.9.
    observed = np.ones(4, dtype=bool)
    got = rank_fuse(posterior, other, observed, 0.5)
    np.testing.assert_array_equal(got, [0.9, 0.3, 0.1, 0.6])


def test_rank_fuse_weight_zero_is_the_posterior() -> None:
    rng = np.random.default_rng(3)
    posterior = rng.random((7, 9))
    posterior[2, 3] = posterior[4, 4]  # a tie stays a tie
    other = rng.random((7, 9))
    observed = rng.random((7, 9)) > 0.3
    got = rank_fuse(posterior, other, observed, 0.0)
    np.testing.assert_array_equal(got, posterior)


def test_rank_fuse_weight_one_takes_the_other_order() -> None:
    posterior = np.array([0.2, 0.8, 0.5])
    other = np.array([3.0, 1.0, 2.0])  # any scale: only its order counts
    got = rank_fuse(posterior, other, np.ones(3, dtype=bool), 1.0)
    np.testing.assert_array_equal(got, [0.8, 0.2, 0.5])


def test_rank_fuse_keeps_values_and_unobserved_cells() -> None:
    rng = np.random.default_rng(5)
    posterior = rng.random((6, 8))
    other = rng.random((6, 8))
    observed = rng.random((6, 8)) > 0.4
    got = rank_fuse(posterior, other, observed, 0.4)
    np.testing.assert_array_equal(got[~observed], posterior[~observed])
    # the observed cells hold the same values (the same histogram: thresholds keep their meaning)
    np.testing.assert_array_equal(np.sort(got[observed]), np.sort(posterior[observed]))
    assert got is not posterior


def test_rank_fuse_refuses_bad_input() -> None:
    p = np.zeros((2, 2))
    with pytest.raises(ConfigError, match="weight"):
        rank_fuse(p, p, np.ones((2, 2), dtype=bool), 1.5)
    with pytest.raises(ConfigError, match="shape"):
        rank_fuse(p, np.zeros((2, 3)), np.ones((2, 2), dtype=bool), 0.5)
