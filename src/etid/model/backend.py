"""Bind the physics (:mod:`etid.model.physics`) to a backend's switching primitives.

The physics module is written once against four switching primitives (``ramp``, ``step``,
``smax``, ``interp``) and two elementary functions (``exp``, ``sin``). :func:`bind` makes
fresh function objects from the *same code objects* whose globals see the backend's
primitives and each other's rebound versions, optionally wrapped (``numba.njit`` for the
exact simulator). No equation is duplicated.
"""

from __future__ import annotations

import types
from collections.abc import Callable
from typing import Any

from etid.model import physics

PRIMITIVES = ("ramp", "step", "smax", "interp", "exp", "sin")
"""The switching primitives and the elementary functions each backend provides."""


def physics_functions() -> dict[str, types.FunctionType]:
    """The physics functions (everything defined in the module, primitives included)."""
    return {
        name: obj
        for name, obj in vars(physics).items()
        if isinstance(obj, types.FunctionType) and obj.__module__ == physics.__name__
    }


def bind(
    primitives: dict[str, Any] | None = None,
    wrap: Callable[[types.FunctionType], Any] | None = None,
) -> types.ModuleType:
    """Physics functions with ``primitives`` substituted, each passed through ``wrap``.

    Returned as a module object, so that compiled code (numba) can resolve ``ph.name``.
    """
    primitives = dict(primitives or {})
    unknown = set(primitives) - set(PRIMITIVES)
    if unknown:
        raise ValueError(f"unknown primitives {sorted(unknown)}")
    g: dict[str, Any] = dict(vars(physics))
    bound: dict[str, Any] = {}
    for name, f in physics_functions().items():
        if name in primitives:
            continue
        nf = types.FunctionType(f.__code__, g, name, f.__defaults__, f.__closure__)
        nf.__doc__ = f.__doc__
        nf.__qualname__ = f.__qualname__
        nf.__module__ = f.__module__
        bound[name] = wrap(nf) if wrap is not None else nf
    for name in PRIMITIVES:
        if name in primitives:
            p = primitives[name]
        else:
            p = getattr(physics, name)
            p = wrap(p) if wrap is not None else p
        bound[name] = p
    g.update(bound)
    mod = types.ModuleType(f"{physics.__name__}[bound]", physics.__doc__)
    for name, obj in vars(physics).items():
        if not name.startswith("__"):
            setattr(mod, name, obj)
    for name, obj in bound.items():
        setattr(mod, name, obj)
    return mod
