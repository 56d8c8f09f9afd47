"""Precision: float64 or float32, chosen by the caller, never by importing the package.

JAX computes in float32 unless its ``jax_enable_x64`` flag is on, and that
flag belongs to the whole process: a library that turned it on when imported
would change every other JAX user's numbers.  So importing `nishita_jax`
leaves it as it is, and

* `enable_float64` is the one switch: call it before the first computation
  (it is ``jax.config.update("jax_enable_x64", True)``, which is what it is
  for if you run other JAX code too).  The command line calls it itself: its
  accuracy targets (exact direct light to 1e-9, the near field of the form
  factors, clean fitting gradients) are set in float64.
* `default_float` is the floating type `pipeline.prepare` uses when given no
  ``dtype``: float64 when x64 is on, else float32.
* `check_float` refuses float64 asked for while x64 is off, which JAX would
  otherwise turn silently into float32.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from numpy.typing import DTypeLike

from .errors import ArgumentError

__all__ = ["enable_float64", "float64_enabled", "default_float", "check_float"]


def enable_float64() -> None:
    """Switch JAX to float64 for this process (``jax_enable_x64``); call it before computing."""
    jax.config.update("jax_enable_x64", True)


def float64_enabled() -> bool:
    """Whether JAX computes in float64 now."""
    return bool(jax.config.jax_enable_x64)


def default_float() -> np.dtype:
    """float64 when x64 is on, else float32."""
    return np.dtype(jnp.float64 if float64_enabled() else jnp.float32)


def check_float(dtype: DTypeLike | None, *, name: str = "dtype") -> np.dtype:
    """`dtype` as a NumPy floating type (None: `default_float`); `ArgumentError` for float64 without x64.

    Only float32 and float64 are accepted.
    """
    if dtype is None:
        return default_float()
    try:
        dt = np.dtype(dtype)
    except TypeError:
        raise ArgumentError(f"{name} must be float32 or float64, got {dtype!r}") from None
    if dt not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ArgumentError(f"{name} must be float32 or float64, got {dt}")
    if dt == np.float64 and not float64_enabled():
        raise ArgumentError(f"{name}=float64 needs JAX's float64: call nishita_jax.enable_float64() (or "
                            "jax.config.update('jax_enable_x64', True)) before computing")
    return dt
