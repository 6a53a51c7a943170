"""The scalar laws written once: interpreted where Python calls them, compiled where numba code calls them.

A law marked :func:`scalar_law` (the hydraulic component laws, the controllers' kernels) stays a plain Python
function. Python callers, such as a ``valve_controller`` node's one call per tick, run it interpreted, which
for these few dozen float operations costs no more than a numba dispatch would (``./ehas bench
--offline-only`` prints both), and such a process never imports numba: that saves it about 0.8 s of CPU at
start (numba's import and its first dispatch, which sets up LLVM).

Compiled code calls the same function: :func:`compiled` (numba's ``njit`` with :data:`JIT_OPTIONS`) first
registers every scalar law imported so far with numba (``numba.extending.register_jitable``), so a compiled
caller inlines it. The floats are the same either way: Python and numba both use the platform's libm and
IEEE operations in source order (no fast-math, no fused multiply-adds); ``tests/test_scalar_laws.py``
compares the two forms of every law.

This module imports numba only when :func:`compiled` runs.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

__all__ = ['JIT_OPTIONS', 'scalar_law', 'compiled', 'compiled_law', 'scalar_laws']

#: numba options of every compiled law and kernel of ehas (on-disk cache, GIL released)
JIT_OPTIONS = {'cache': True, 'nogil': True}

F = TypeVar('F', bound=Callable[..., Any])

_LAWS: list[Callable[..., Any]] = []
_REGISTERED: set[Callable[..., Any]] = set()
_COMPILED: dict[Callable[..., Any], Any] = {}


def scalar_law(fn: F) -> F:
    """Mark ``fn`` (scalars in, a scalar or a tuple of scalars out) as callable from compiled code too.

    Returns ``fn`` itself: Python callers run it interpreted."""
    _LAWS.append(fn)
    if _REGISTERED:                       # numba is loaded already: register at once
        _register()
    return fn


def scalar_laws() -> tuple[Callable[..., Any], ...]:
    """Every law marked so far, in the order of marking."""
    return tuple(_LAWS)


def _register() -> None:
    from numba.extending import register_jitable
    for fn in _LAWS:
        if fn not in _REGISTERED:
            register_jitable(fn)
            _REGISTERED.add(fn)


def compiled(fn: F | None = None, **options: Any) -> Any:
    """``numba.njit(**JIT_OPTIONS, **options)``, after registering the scalar laws imported so far.

    Use as ``@compiled`` or ``@compiled(parallel=True)``. A compiled function's callees are resolved when it is
    first called; its module imports the laws it calls before it is decorated, so they are registered."""
    import numba
    _register()
    jit = numba.njit(**{**JIT_OPTIONS, **options})
    return jit if fn is None else jit(fn)


def compiled_law(fn: Callable[..., Any]) -> Any:
    """The compiled form of the scalar law ``fn`` (one numba dispatcher per law, made on first use).

    For a Python caller that runs a law in a loop where interpreting it would cost (an iterative solve),
    and for the tests that compare the two forms."""
    if fn not in _LAWS:
        raise ValueError(f'{getattr(fn, "__qualname__", fn)!r} is not a scalar law')
    if fn not in _COMPILED:
        _COMPILED[fn] = compiled(fn)
    return _COMPILED[fn]
