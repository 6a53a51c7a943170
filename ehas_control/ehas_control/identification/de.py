"""Differential evolution on the same cost Is (3.12d), a comparison with the RCGA of thesis sec. 3.5 [A]."""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .problem import IdentificationProblem
from .rcga import GAResult, IdentificationResult


@dataclass(frozen=True)
class DEResult:
    """scipy differential evolution on the same Is: best vector (SI), Is, best Is per generation."""

    best: np.ndarray
    best_cost: float
    history: np.ndarray
    evaluations: int
    iterations: int
    message: str
    wall_time: float


def identify_de(problem: IdentificationProblem, seed: Any = 0, *, maxiter: int = 100, popsize: int = 15,
                tol: float = 1e-3, **kwargs: Any) -> DEResult:
    """Minimise Is with ``scipy.optimize.differential_evolution`` (vectorised: one batched call per generation).

    Non-finite costs are replaced by a large finite penalty (DE's statistics need
    finite energies). No polishing (Is is not smooth). Extra keyword arguments go
    to ``differential_evolution``.
    """
    from scipy.optimize import differential_evolution

    penalty = 10.0 * problem.duration * float(problem.base_model.cylinder.stroke)
    count = [0]

    def func(xt: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(xt.T) if xt.ndim == 2 else xt[None, :]
        count[0] += X.shape[0]
        c = problem.cost(X)
        return np.where(np.isfinite(c), c, penalty)

    hist: list[float] = []

    def callback(intermediate_result) -> None:
        hist.append(float(intermediate_result.fun))

    started = time.perf_counter()
    res = differential_evolution(func, list(zip(problem.lower, problem.upper)), maxiter=maxiter, popsize=popsize,
                                 tol=tol, rng=np.random.default_rng(seed), polish=False, vectorized=True,
                                 updating='deferred', callback=callback, **kwargs)
    wall = time.perf_counter() - started
    return DEResult(best=np.asarray(res.x, dtype=np.float64), best_cost=float(res.fun), history=np.array(hist),
                    evaluations=count[0], iterations=int(res.nit), message=str(res.message), wall_time=wall)


def identify_de_runs(problem: IdentificationProblem, runs: int = 5, seed: Any = 0, *, maxiter: int = 100,
                     popsize: int = 15, tol: float = 1e-3,
                     progress: Callable[[int, int, np.ndarray], Any] | None = None) -> IdentificationResult:
    """``runs`` independent :func:`identify_de` runs (run i on the stream ``SeedSequence(seed).spawn(runs)[i]``)
    as an :class:`IdentificationResult`: the same statistics over the runs (3.12f,g) as the RCGA's.
    ``generations`` are DE iterations; a run counts as converged when it stopped before ``maxiter``.
    ``progress(run_index, runs_left, best_cost_per_finished_run)`` is called after every run."""
    if runs < 1:
        raise ValueError('runs must be >= 1')
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    started = time.perf_counter()
    results: list[GAResult] = []
    for i, child in enumerate(ss.spawn(runs)):
        de = identify_de(problem, seed=child, maxiter=maxiter, popsize=popsize, tol=tol)
        hist = de.history if de.history.size else np.array([de.best_cost])
        results.append(GAResult(best=de.best, best_cost=de.best_cost, history=hist, generations=de.iterations,
                                evaluations=de.evaluations, converged=de.iterations < maxiter))
        if progress is not None:
            progress(i, runs - i - 1, np.array([r.best_cost for r in results]))
    wall = time.perf_counter() - started
    glen = max(len(r.history) for r in results)
    hist = np.array([np.concatenate([r.history, np.full(glen - len(r.history), r.history[-1])]) for r in results])
    return IdentificationResult(kind=problem.kind, parameters=problem.parameters,
                                estimates=np.array([r.best for r in results]),
                                costs=np.array([r.best_cost for r in results]), history=hist,
                                generations=np.array([r.generations for r in results]),
                                evaluations=sum(r.evaluations for r in results), wall_time=wall,
                                runs=tuple(results), seed=seed)
