"""Argument checks shared by the public API: integers, thread counts, float and index arrays.

The rule for integer arguments (counts, seeds, iteration limits, thread counts, indices):
a Python ``int`` or a numpy integer within the argument's range is accepted; ``bool``
(``True`` is not a count), floats (even integral ones such as ``2.0``) and anything else
are refused, as are values outside the range, with a :class:`TensegrityInputError` that
names the argument and the allowed range. Arrays follow the same rule by dtype: float
arrays must be real (a complex array is refused, not stripped of its imaginary part) and
index arrays must have an integer dtype.

Example:
    >>> integer(np.int32(3), "count", 1)
    3
    >>> try:
    ...     integer(2.0, "count", 1, 10)
    ... except _core.TensegrityInputError as e:
    ...     print(e)
    count: must be an integer in [1, 10], got 2.0
"""

from __future__ import annotations

import operator
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tensegrity_rs import _core

SIZE_MAX = 2**63 - 1
"""Largest count or size (fits both Rust's usize and numpy's int64)."""
SEED_MAX = 2**64 - 1
"""Largest seed (a Rust u64)."""
DEFAULTS: dict[str, dict[str, Any]] = _core.default_settings()
"""The Rust defaults of the solver, IK and morph settings (``DEFAULTS["solver"]["tol"]``):
public signatures take their defaults from here, so each is written once, in Rust."""


def integer(value: Any, name: str, low: int = 0, high: int = SIZE_MAX) -> int:
    """``value`` as an ``int`` when it is an integer in ``[low, high]``; else an error."""
    if not isinstance(value, bool | np.bool_):
        try:
            number = operator.index(value)
        except TypeError:
            number = None
        if number is not None and low <= number <= high:
            return number
    raise _core.TensegrityInputError(
        f"{name}: must be an integer in [{low}, {high}], got {value!r}"
    )


def threads(value: Any) -> int | None:
    """A thread count: None (all cores) or an integer; its range, ``[1, MAX_THREADS]``, is
    checked once, by the core (``batch::thread_count``)."""
    return None if value is None else integer(value, "threads")


def floats(values: ArrayLike, name: str) -> NDArray[np.float64]:
    """A C-contiguous float64 array of real numbers (bool, integer or float input)."""
    arr = _array(values, name)
    if arr.dtype.kind not in "biuf":
        raise _core.TensegrityInputError(
            f"{name}: must be an array of real numbers, got dtype {arr.dtype}"
        )
    return np.ascontiguousarray(arr, dtype=np.float64)


def indices(values: ArrayLike, name: str) -> NDArray[np.int64]:
    """A C-contiguous int64 array from integer input (floats and bools are refused)."""
    arr = _array(values, name)
    if arr.size == 0:
        return np.zeros(arr.shape, np.int64)
    if arr.dtype.kind not in "iu":
        raise _core.TensegrityInputError(f"{name}: must be integers, got dtype {arr.dtype}")
    if arr.dtype.kind == "u" and arr.max() > SIZE_MAX:
        raise _core.TensegrityInputError(f"{name}: values must be at most {SIZE_MAX}")
    return np.ascontiguousarray(arr, dtype=np.int64)


def _array(values: ArrayLike, name: str) -> np.ndarray:
    try:
        return np.asarray(values)
    except (TypeError, ValueError) as e:  # ragged nesting, unconvertible objects
        raise _core.TensegrityInputError(f"{name}: is not an array of numbers ({e})") from None
