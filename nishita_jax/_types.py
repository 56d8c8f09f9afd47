"""Array aliases used in annotations: shapes are named, as in jaxtyping.

What is checked, and where: in the test session only (a user's run checks
nothing and pays nothing). tests/conftest.py installs jaxtyping's import
hook, ``jaxtyping.install_import_hook("nishita_jax", beartype)``, before the
package is imported, so every function, method and dataclass of every module
of the package is wrapped in ``@jaxtyped(typechecker=beartype)``:

* each argument and return value against its annotation: the array type
  (`NDArray` is NumPy only, `Array` JAX only, `AnyArray` either), the dtype
  kind (`Float`, `Int` signed, `UInt` unsigned, `Bool`), the rank, the fixed
  sizes, and each named size the same throughout one call (``"N 3"`` and
  ``" N"`` agree); a name starting with ``_`` (``"_P 4"``) is not tied, for
  the items of a tuple or list that differ in length. JAX tracers are checked
  as arrays, so a jitted function is checked when it is traced;
* plain hints too (``int``, ``float`` -- an int passes, as PEP 484 reads it --,
  ``Literal``, ``X | None``, protocols, the package's classes); of a list,
  tuple or dict beartype checks one item per call (its O(1) strategy), not all;
* a dataclass with ``__post_init__`` (the lights, `Scene`, `Photometry`,
  `PackedVisibility`) has its fields checked as ``__post_init__`` leaves them,
  not its arguments, since it takes lists and refuses bad values itself; the
  parts of a `Scene` (`Sensor`, `Grid`, `SolveSettings`, ...) are not checked
  on construction (`Scene.__post_init__` refuses them naming the key), their
  methods are. Other dataclasses and ``eqx.Module``s are checked on
  construction.

Not checked: the shape inside a bare `NDArray` or `ArrayLike` (a list is taken
where written ``Float[NDArray, " 3"] | Sequence[float]``), code run in other
processes (the CLI's subprocesses, the notebooks), and calls inside
``helpers.unchecked()``, which the tests of the package's own refusals of bad
values use. ``NISHITA_JAX_TYPECHECK=0`` runs the tests without the hook.
tests/test_annotations.py shows a wrong shape raising ``jaxtyping.TypeCheckError``
and that every module's functions carry the check.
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

#: what np.asarray takes: arrays, nested lists, numbers (the shape is the docstring's)
ArrayLike = npt.ArrayLike
