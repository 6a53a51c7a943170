"""The independent Radau references' solutions, kept beside the tests and keyed by everything they depend on.

A Radau reference at rtol 1e-10 costs minutes (the leg's circle: about 5 min on a quiet machine, 15-20 under
load; the quadruped's heave window: 3-4 min), while the compiled plant it checks runs in a second. The
solution is a function of the reference's source files, its initial state and the held voltages alone, so
:func:`cached` stores it in ``tests/data/reference/<name>-<key>.npz`` with ``key`` the SHA-256 of all of them:
a change to the reference model, to the rig file it reads or to the inputs (the kernel's rest state and
holding voltages, which the scenario starts from) gives another key and the reference is solved again. The
plant kernel itself is always run. ``EHAS_REFERENCE_SOLVE=1`` ignores the stored solutions (and writes fresh
ones); the stored file also holds the wall time the solve took, which the tests print.
"""
from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
STORE = HERE / 'data' / 'reference'


def key_of(parts: Sequence[object]) -> str:
    """SHA-256 (first 16 hex digits) of ``parts``: files (Path: their bytes), arrays (their dtype, shape and
    bytes) and anything else by its ``repr``."""
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, Path):
            h.update(p.name.encode() + b'\0' + p.read_bytes())
        elif isinstance(p, np.ndarray):
            a = np.ascontiguousarray(p)
            h.update(f'{a.dtype.str}{a.shape}'.encode() + a.tobytes())
        else:
            h.update(repr(p).encode())
        h.update(b'\1')
    return h.hexdigest()[:16]


def cached(name: str, parts: Sequence[object], solve: Callable[[], tuple[dict[str, np.ndarray], float]]
           ) -> tuple[dict[str, np.ndarray], float, bool]:
    """(arrays, solve seconds, whether stored) of reference ``name`` for ``parts`` (see :func:`key_of`).

    ``solve()`` returns the arrays and the seconds it took; it runs when no stored solution has this key (or
    ``EHAS_REFERENCE_SOLVE=1``), and its result replaces any stored solution of the same name."""
    path = STORE / f'{name}-{key_of(parts)}.npz'
    if path.exists() and os.environ.get('EHAS_REFERENCE_SOLVE') != '1':
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files if k != 'solve_seconds'}
            return arrays, float(z['solve_seconds']), True
    arrays, seconds = solve()
    STORE.mkdir(parents=True, exist_ok=True)
    for old in STORE.glob(f'{name}-*.npz'):
        old.unlink()
    tmp = path.with_suffix('.tmp.npz')
    np.savez_compressed(tmp, solve_seconds=np.float64(seconds), **arrays)
    tmp.replace(path)
    return arrays, seconds, False
