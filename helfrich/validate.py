"""Validators of user-given numbers: one message style for the library, the options and
the command line ("<name> must be ..., got ...")."""

from __future__ import annotations

import math
import numbers

__all__ = ["finite_number", "integer"]


def finite_number(name: str, x, *, positive: bool = False, nonnegative: bool = False) -> float:
    """``x`` as a float; ``ValueError`` naming ``name`` unless it is a finite real number
    (and > 0 with ``positive``, >= 0 with ``nonnegative``). Booleans are rejected.

    Examples
    --------
    >>> finite_number("kappa_b", "2")
    2.0
    >>> finite_number("gtol", -1, positive=True)
    Traceback (most recent call last):
    ...
    ValueError: gtol must be > 0, got -1.0
    """
    if isinstance(x, bool):
        raise ValueError(f"{name} must be a number, got {x!r}")
    try:
        val = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {x!r}") from None
    if not math.isfinite(val):
        raise ValueError(f"{name} must be finite, got {x!r}")
    if positive and not val > 0:
        raise ValueError(f"{name} must be > 0, got {val}")
    if nonnegative and val < 0:
        raise ValueError(f"{name} must be >= 0, got {val}")
    return val


def integer(name: str, x, *, minimum: int = 0) -> int:
    """``x`` as an int >= ``minimum``; ``ValueError`` naming ``name`` otherwise (floats with
    an integral value are accepted, booleans are not).

    Examples
    --------
    >>> integer("max_iter", 10.0)
    10
    """
    ok = isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(x) and int(x) == x
    if not ok or int(x) < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {x!r}")
    return int(x)
