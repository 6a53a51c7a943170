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

__all__ = ['JIT_OPTIONS', 'scalar_law', 'compiled', 'inlined', 'compiled_law', 'scalar_laws', 'preload_cython_linalg']

#: numba options of every compiled law and kernel of ehas (on-disk cache, GIL released)
JIT_OPTIONS = {'cache': True, 'nogil': True}

F = TypeVar('F', bound=Callable[..., Any])

_LAWS: list[Callable[..., Any]] = []
_REGISTERED: set[Callable[..., Any]] = set()
_COMPILED: dict[Callable[..., Any], Any] = {}
_PRELOADED: list[list[str]] = []     # what preload_cython_linalg loaded, once the first compiled() ran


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


def preload_cython_linalg() -> list[str]:
    """Load scipy's two Cython BLAS and LAPACK modules (``scipy.linalg.cython_blas``, ``cython_lapack``) from
    their extension files, unless loaded already; returns the names loaded here.

    numba's first compile or cache load in a process (``numba.np.arraymath``'s BLAS check, and
    ``ensure_lapack`` for ``np.linalg``) runs ``import scipy.linalg.cython_blas``, which executes the whole
    ``scipy.linalg`` package first: 0.28 s of CPU at the start of every plant process, on the critical path
    of a run's first tick, against 3-11 ms for the two self-contained extension modules (docs/timing.md,
    "Session 19"). Registered under their own names, they are what numba's import and its C helpers
    (``__pyx_capi__``) find; ``scipy.linalg`` itself is imported as usual by whoever asks for it (and then
    ``scipy.linalg.cython_blas`` is reached by import, not as an attribute). Where scipy is missing or laid out
    otherwise, nothing is loaded here and numba imports the modules its own way."""
    import importlib.machinery
    import importlib.util
    import os
    import sys
    spec = importlib.util.find_spec('scipy')
    if spec is None or not spec.submodule_search_locations:
        return []
    folder = os.path.join(list(spec.submodule_search_locations)[0], 'linalg')
    loaded = []
    for short in ('cython_blas', 'cython_lapack'):
        name = f'scipy.linalg.{short}'
        if name in sys.modules:
            continue
        path = next((p for p in (os.path.join(folder, short + suffix)
                                 for suffix in importlib.machinery.EXTENSION_SUFFIXES) if os.path.exists(p)), None)
        if path is None:
            continue
        found = importlib.util.spec_from_file_location(name, path)
        if found is None or found.loader is None:
            continue
        module = importlib.util.module_from_spec(found)
        sys.modules[name] = module
        try:
            found.loader.exec_module(module)
        except Exception:  # noqa: BLE001 - numba's own import then finds the module (or says what is wrong)
            del sys.modules[name]
            continue
        loaded.append(name)
    return loaded


def compiled(fn: F | None = None, **options: Any) -> Any:
    """``numba.njit(**JIT_OPTIONS, **options)``, after registering the scalar laws imported so far (and, once,
    :func:`preload_cython_linalg`).

    Use as ``@compiled`` or ``@compiled(parallel=True)``. A compiled function's callees are resolved when it is
    first called; its module imports the laws it calls before it is decorated, so they are registered."""
    if not _PRELOADED:
        _PRELOADED.append(preload_cython_linalg())
    import numba
    _register()
    jit = numba.njit(**{**JIT_OPTIONS, **options})
    return jit if fn is None else jit(fn)


def inlined(fn: F) -> F:
    """:func:`compiled` with numba's ``inline='always'``: every compiled caller gets the function's body in its
    own code (numba IR inlining), not a call into another library, which LLVM cannot optimise across.

    For the small helpers of a hot kernel. Each call site is a copy to type and optimise, so a function inlined
    at many sites lengthens the compile (once per source change: the cache is kept). Python callers get a
    dispatcher as from :func:`compiled`."""
    return compiled(inline='always')(fn)


def compiled_law(fn: Callable[..., Any]) -> Any:
    """The compiled form of the scalar law ``fn`` (one numba dispatcher per law, made on first use).

    For a Python caller that runs a law in a loop where interpreting it would cost (an iterative solve),
    and for the tests that compare the two forms."""
    if fn not in _LAWS:
        raise ValueError(f'{getattr(fn, "__qualname__", fn)!r} is not a scalar law')
    if fn not in _COMPILED:
        _COMPILED[fn] = compiled(fn)
    return _COMPILED[fn]
