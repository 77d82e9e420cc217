"""Argument checks shared by the public API: integers, reals, thread counts, float, index
and flag arrays, structures.

The rule for integer arguments (counts, seeds, iteration limits, thread counts, indices):
a Python ``int`` or a numpy integer within the argument's range is accepted; ``bool``
(``True`` is not a count), floats (even integral ones such as ``2.0``) and anything else
are refused, as are values outside the range, with a :class:`TensegrityInputError` that
names the argument and the allowed range. Real scalars (tolerances, margins) are an
``int``, ``float`` or numpy integer or floating scalar; ``bool``, strings, None, complex
numbers and sequences are refused (ranges are the Rust core's to check). Arrays follow the
same rule by dtype: float arrays must be real (a complex array is refused, not stripped of
its imaginary part), index arrays must have an integer dtype and flag arrays a bool dtype.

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
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tensegrity_rs import _core

if TYPE_CHECKING:
    from tensegrity_rs.structure import Structure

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


def real(value: Any, name: str) -> float:
    """``value`` as a ``float`` when it is a real number (``int``, ``float``, a numpy integer
    or floating scalar, or a 0-d array of those); else an error naming ``name``. Ranges are
    not checked here.

    Example:
        >>> real(np.float32(0.5), "tol"), real(3, "tol")
        (0.5, 3.0)
        >>> try:
        ...     real("x", "tol")
        ... except _core.TensegrityInputError as e:
        ...     print(e)
        tol: must be a real number, got 'x'
    """
    number = value
    if isinstance(value, np.ndarray) and value.ndim == 0:
        number = value[()]
    if isinstance(number, int | float | np.integer | np.floating) and not isinstance(
        number, bool | np.bool_
    ):
        try:
            return float(number)
        except OverflowError:  # an int beyond the float range
            pass
    raise _core.TensegrityInputError(f"{name}: must be a real number, got {value!r}")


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
    return np.asarray(arr, dtype=np.float64, order="C")  # 0-d stays 0-d


def indices(values: ArrayLike, name: str) -> NDArray[np.int64]:
    """A C-contiguous int64 array from integer input (floats and bools are refused)."""
    arr = _array(values, name)
    if arr.size == 0:
        return np.zeros(arr.shape, np.int64)
    if arr.dtype.kind not in "iu":
        raise _core.TensegrityInputError(f"{name}: must be integers, got dtype {arr.dtype}")
    if arr.dtype.kind == "u" and arr.max() > SIZE_MAX:
        raise _core.TensegrityInputError(f"{name}: values must be at most {SIZE_MAX}")
    return np.asarray(arr, dtype=np.int64, order="C")


def pair(value: Any, name: str) -> tuple[float, float]:
    """Two real numbers ``(lo, hi)`` (each by :func:`real`); else an error naming ``name``.

    Example:
        >>> pair((0.1, 2), "bounds")
        (0.1, 2.0)
    """
    if not isinstance(value, str | bytes):
        try:
            lo, hi = value
        except (TypeError, ValueError):
            pass
        else:
            return real(lo, name), real(hi, name)
    raise _core.TensegrityInputError(f"{name}: must be two numbers (lo, hi), got {value!r}")


def flag(value: Any, name: str) -> bool:
    """One Python or numpy bool (an int or a string is refused: ``keep_slack=1`` is more
    likely a misplaced argument than a choice).

    Example:
        >>> flag(np.True_, "keep_slack")
        True
        >>> try:
        ...     flag(1, "keep_slack")
        ... except _core.TensegrityInputError as e:
        ...     print(e)
        keep_slack: must be True or False, got 1
    """
    if not isinstance(value, bool | np.bool_):
        raise _core.TensegrityInputError(f"{name}: must be True or False, got {value!r}")
    return bool(value)


def flags(values: ArrayLike, name: str) -> NDArray[np.bool_]:
    """A C-contiguous bool array from bool input (integers, floats and strings are refused:
    ``0.1`` or ``"no"`` is not a flag).

    Example:
        >>> flags(np.arange(3) < 1, "actuated").tolist()
        [True, False, False]
        >>> try:
        ...     flags([0, 1], "actuated")
        ... except _core.TensegrityInputError as e:
        ...     print(e)
        actuated: must be a bool array, got dtype int64
    """
    arr = _array(values, name)
    if arr.size == 0:
        return np.zeros(arr.shape, np.bool_)
    if arr.dtype != np.bool_:
        raise _core.TensegrityInputError(f"{name}: must be a bool array, got dtype {arr.dtype}")
    return np.asarray(arr, order="C")


def structure_arg(value: Any, name: str = "structure") -> Structure:
    """``value`` when it is a :class:`tensegrity_rs.Structure`; else an error naming ``name``.

    Example:
        >>> try:
        ...     structure_arg(5)
        ... except _core.TensegrityInputError as e:
        ...     print(e)
        structure: must be a tensegrity_rs.Structure, got int
    """
    from tensegrity_rs.structure import Structure  # lazily: structure.py imports this module

    if not isinstance(value, Structure):
        raise _core.TensegrityInputError(
            f"{name}: must be a tensegrity_rs.Structure, got {type(value).__name__}"
        )
    return value


def _array(values: ArrayLike, name: str) -> np.ndarray:
    try:
        return np.asarray(values)
    except (TypeError, ValueError) as e:  # ragged nesting, unconvertible objects
        raise _core.TensegrityInputError(f"{name}: is not an array of numbers ({e})") from None
