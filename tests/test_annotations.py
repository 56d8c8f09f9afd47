"""The shape annotations are checked in the tests (tests/conftest.py, nishita_jax/_types.py)."""

import dataclasses
import inspect
import os
import sys

import jax
import jax.numpy as jnp
import jaxtyping
import numpy as np
import pytest
from helpers import unchecked

from nishita_jax import PointLight, SolveSettings, box_polyhedron, fit, load_example
from nishita_jax._polyclip import clip_halfspace
from nishita_jax.errors import SceneError
from nishita_jax.formfactor import DenseFormFactors, FormFactorStats

pytestmark = pytest.mark.skipif(os.environ.get("NISHITA_JAX_TYPECHECK", "1") == "0", reason="the hook is turned off")

SQUARES = np.array([[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]] * 2, dtype=float)
PLANE = np.array([1.0, 0.0, 0.0, -0.5])


def test_a_wrong_shape_is_a_type_check_error():
    poly, count = clip_halfspace(SQUARES, np.array([4, 4]), PLANE)
    assert poly.shape == (2, 5, 3) and count.tolist() == [4, 4]
    # N is 2 in poly and 3 in count: consistent within the call, or refused
    with pytest.raises(jaxtyping.TypeCheckError, match="clip_halfspace"):
        clip_halfspace(SQUARES, np.array([4, 4, 4]), PLANE)
    # the last axis of poly is written 3
    with pytest.raises(jaxtyping.TypeCheckError, match="clip_halfspace"):
        clip_halfspace(SQUARES[..., :2], np.array([4, 4]), PLANE)
    # a dtype: counts are integers
    with pytest.raises(jaxtyping.TypeCheckError, match="clip_halfspace"):
        clip_halfspace(SQUARES, np.array([4.0, 4.0]), PLANE)
    # without the hook (a user's session) the function's own check refuses it
    with unchecked(), pytest.raises(ValueError, match="count"):
        clip_halfspace(SQUARES, np.array([4, 4, 4]), PLANE)


def test_jax_operators_are_checked_under_jit_too():
    stats = FormFactorStats("dense", 3, "float64", 3, 0, 0.0, 0.0, 0, 0.0, 0.0, 0)
    op = DenseFormFactors(matrix=jnp.eye(3) * 0.1, info=stats)
    matvec = jax.jit(lambda x: op.matvec(x))  # x is a tracer inside: checked all the same
    assert np.allclose(matvec(jnp.ones(3)), 0.1)
    with pytest.raises(jaxtyping.TypeCheckError, match="matvec"):
        matvec(jnp.ones((3, 3)))
    # P is 3 in the map and 4 in c
    light_scale = jax.jit(fit._light_scale)
    assert light_scale(jnp.ones((2, 3)), jnp.ones(3)).shape == (2,)
    with pytest.raises(jaxtyping.TypeCheckError, match="_light_scale"):
        light_scale(jnp.ones((2, 3)), jnp.ones(4))


def test_a_dataclass_is_checked_as_its_post_init_leaves_it():
    light = PointLight([1, 2, 3], 7)  # lists and ints in, as a user writes them
    assert light.position.dtype == np.float64
    # a scene's part takes any value, and the Scene refuses it naming the key
    scene = load_example("empty-room")
    with pytest.raises(SceneError, match="solve.method"):
        dataclasses.replace(scene, solve=SolveSettings(method="gauss"))


def test_every_module_of_the_package_is_checked():
    """Every function defined at the top of a module of the package carries the check."""
    modules = {name: m for name, m in sys.modules.items() if name == "nishita_jax" or name.startswith("nishita_jax.")}
    assert len(modules) > 40
    bare = []
    for name, module in modules.items():
        if name.endswith("_visibility_without_embree"):  # test_visibility's own copy, loaded by path
            continue
        for fname, fn in vars(module).items():
            if inspect.isfunction(fn) and fn.__module__ == name and not hasattr(fn, "__wrapped__"):
                bare.append(f"{name}.{fname}")
    assert not bare, bare
    assert hasattr(box_polyhedron, "__wrapped__")
