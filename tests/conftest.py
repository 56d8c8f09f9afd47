import os

# float64 for the tests (STYLE.md), and for the processes they start unless they say otherwise
os.environ.setdefault("JAX_ENABLE_X64", "1")
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import dataclasses  # noqa: E402
import functools  # noqa: E402
import importlib  # noqa: E402
import inspect  # noqa: E402
import sys  # noqa: E402
import typing  # noqa: E402

import beartype  # noqa: E402
import jaxtyping  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

# Every function and dataclass of the package gets @jaxtyped(typechecker=beartype)
# at import, so the shapes written in its annotations are checked, consistently
# within each call, in every test (nishita_jax/_types.py says what this covers).
# is_pep484_tower: an int passes where float is written, as PEP 484 reads it.
# NISHITA_JAX_TYPECHECK=0 turns it all off, to time the suite without it.
TYPECHECK = os.environ.get("NISHITA_JAX_TYPECHECK", "1") != "0"
_TYPECHECKER = "beartype.beartype(conf=beartype.BeartypeConf(is_pep484_tower=True))"
# the package's modules that only `import nishita_jax` leaves out (imported lazily)
_LAZY_MODULES = ("nishita_jax.fit", "nishita_jax.cli", "nishita_jax.bench")

if TYPECHECK:
    # the hook only sees modules imported after it
    if "nishita_jax" in sys.modules:
        raise RuntimeError("nishita_jax was imported before tests/conftest.py could install the jaxtyping hook")
    jaxtyping.install_import_hook("nishita_jax", _TYPECHECKER)

import nishita_jax  # noqa: E402


def _fields_checked_after_post_init(cls: type) -> None:
    """Check a dataclass's fields as its __post_init__ leaves them, not its arguments.

    A scene's dataclasses (Scene, Sensor, the lights, ...) take lists and
    numbers and are their own validators: a bad value is refused with a
    SceneError naming the field, which the tests pin, and the reader hands them
    raw values for that. So the hook's check of the arguments is replaced by one
    of the fields once __post_init__ has converted and refused what it must.
    """
    init = inspect.unwrap(cls.__init__)
    hints = typing.get_type_hints(cls)
    fields = [f.name for f in dataclasses.fields(cls)]

    def fields_of(**values: object) -> None:
        pass

    fields_of.__signature__ = inspect.Signature(
        [inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, annotation=hints[name]) for name in fields]
    )
    fields_of.__qualname__ = f"{cls.__qualname__}.fields"
    fields_of.__module__ = cls.__module__
    check = jaxtyping.jaxtyped(fields_of, typechecker=eval(_TYPECHECKER))  # the hook's own checker

    @functools.wraps(init)
    def __init__(self, *args, **kwargs):
        init(self, *args, **kwargs)
        check(**{name: getattr(self, name) for name in fields})

    cls.__init__ = __init__


# The parts of a Scene take any value and are refused, naming the key, by
# Scene.__post_init__ (SolveSettings(method="gauss") is built, then refused):
# their constructors are not checked; their methods are, and so is the Scene.
_PARTS_THE_SCENE_CHECKS = ("Surface", "Patch", "Sensor", "Grid", "Camera", "MeshSettings", "SolveSettings", "FitSettings")

_DONE: set[str] = set()


def _check_dataclasses_after_post_init() -> None:
    for name, module in list(sys.modules.items()):
        if name in _DONE or not (name == "nishita_jax" or name.startswith("nishita_jax.")):
            continue
        _DONE.add(name)
        for obj in vars(module).values():
            if not (isinstance(obj, type) and obj.__module__ == name and dataclasses.is_dataclass(obj)):
                continue
            if name == "nishita_jax.scene" and obj.__name__ in _PARTS_THE_SCENE_CHECKS:
                obj.__init__ = inspect.unwrap(obj.__init__)
            elif hasattr(obj, "__post_init__"):
                _fields_checked_after_post_init(obj)


if TYPECHECK:
    for _name in _LAZY_MODULES:
        importlib.import_module(_name)
    _check_dataclasses_after_post_init()


def pytest_collection_finish(session):
    # a module a test file imported itself, past the ones above
    if TYPECHECK:
        _check_dataclasses_after_post_init()


nishita_jax.enable_float64()

settings.register_profile("ci", max_examples=30, deadline=None, derandomize=True)
settings.load_profile("ci")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
