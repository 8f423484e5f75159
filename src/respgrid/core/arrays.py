"""Reading arrays as the batch entry points take them: 1-D float64, with our error otherwise."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from respgrid.errors import ConfigError

__all__ = ["reading_array"]


def reading_array(values: ArrayLike, name: str, count: int | None = None) -> NDArray[np.float64]:
    """``values`` as a contiguous 1-D float64 array of ``count`` readings (a scalar is one).

    Raises
    ------
    ConfigError
        Not numbers (strings, None, ragged lists, complex), not 1-D, or not ``count`` long.

    Examples
    --------
    >>> reading_array([1, 2], "x").tolist()
    [1.0, 2.0]
    >>> reading_array([[1, 2], [3, 4]], "x")
    Traceback (most recent call last):
    ...
    respgrid.errors.ConfigError: update_many: x must be 1-D, one value per reading (got shape ...)
    """
    try:
        array = np.asarray(values)
        if array.dtype.kind not in "biuf":
            raise TypeError(f"dtype {array.dtype}")
        array = np.ascontiguousarray(np.atleast_1d(array.astype(np.float64)))
    except (TypeError, ValueError) as exc:
        shown = repr(values)
        shown = shown if len(shown) <= 60 else shown[:57] + "..."
        raise ConfigError(
            f"update_many: {name} must be real numbers, one per reading (got {shown}: {exc})"
        ) from None
    if array.ndim != 1:
        raise ConfigError(
            f"update_many: {name} must be 1-D, one value per reading (got shape {array.shape})"
        )
    if count is not None and array.shape[0] != count:
        raise ConfigError(f"update_many: {name} has shape {array.shape}, x has ({count},)")
    return array
