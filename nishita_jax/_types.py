"""Array aliases used in annotations: shapes are named, as in jaxtyping.

Annotations document; they are checked at run time in the tests only.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Array, Bool, Float, Int

__all__ = ["Array", "Bool", "Float", "Int", "NDArray"]

NDArray = np.ndarray
