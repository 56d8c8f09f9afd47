"""Array aliases used in annotations: shapes are named, as in jaxtyping.

Annotations document; they are checked at run time in the tests only.
"""

from __future__ import annotations

from typing import Union

import numpy as np
import numpy.typing as npt
from jaxtyping import Array, Bool, Float, Int, UInt

__all__ = ["AnyArray", "Array", "ArrayLike", "Bool", "Float", "Int", "NDArray", "UInt"]

NDArray = np.ndarray

#: a JAX or a NumPy array, for the entry points that take either and convert
AnyArray = Union[Array, np.ndarray]

# numpy's ArrayLike leaves Python's bool, int and float to the numeric tower
# (a float passes where complex is written), which beartype does not apply
ArrayLike = Union[npt.ArrayLike, bool, int, float]
