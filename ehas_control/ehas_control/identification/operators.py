"""RCGA operators (thesis sec. 3.5): fitness from Is, roulette selection, BLX-alpha, non-uniform mutation."""
from __future__ import annotations

import math

import numpy as np


def fitness_from_cost(cost: np.ndarray, kind: str = 'inverse', exponent: float = 1.0) -> np.ndarray:
    """Roulette fitness, rising as Is falls: ``'inverse'`` (Is_min/Is)^exponent (1/Is up to a factor
    for exponent 1; inf -> 0), or ``'rank'`` (N..1 by Is, inf -> 0)."""
    cost = np.asarray(cost, dtype=np.float64)
    if kind == 'inverse':
        fin = np.isfinite(cost)
        if not np.any(fin):
            return np.zeros(cost.size)
        ref = max(float(np.min(cost[fin])), 1e-300)
        with np.errstate(divide='ignore', over='ignore'):
            f = np.where(fin, (ref / np.maximum(cost, 1e-300)) ** exponent, 0.0)
        return f
    if kind == 'rank':
        order = np.argsort(np.where(np.isfinite(cost), cost, np.inf), kind='stable')
        f = np.empty(cost.size)
        f[order] = np.arange(cost.size, 0, -1, dtype=np.float64)
        f[~np.isfinite(cost)] = 0.0
        return f
    raise ValueError(f'fitness {kind!r}: valid are inverse, rank')


def roulette_select(fitness: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` indices drawn with replacement with probability proportional to ``fitness`` (all zero: uniform)."""
    f = np.asarray(fitness, dtype=np.float64)
    total = f.sum()
    if not (total > 0.0 and math.isfinite(total)):
        return rng.integers(0, f.size, size=n)
    cum = np.cumsum(f / total)
    cum[-1] = 1.0
    return np.minimum(np.searchsorted(cum, rng.random(n), side='right'), f.size - 1)


def blx_interval(a: np.ndarray, b: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                 alpha: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """BLX-alpha sampling interval: [min - alpha I, max + alpha I], I = |a - b|, clipped to the bounds."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    lo = np.minimum(a, b)
    hi = np.maximum(a, b)
    span = hi - lo
    return np.maximum(lo - alpha * span, lower), np.minimum(hi + alpha * span, upper)


def blx_alpha(a: np.ndarray, b: np.ndarray, lower: np.ndarray, upper: np.ndarray, alpha: float,
              rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Two BLX-alpha offspring of parents a, b: every parameter drawn uniformly in :func:`blx_interval`."""
    lo, hi = blx_interval(a, b, lower, upper, alpha)
    u = rng.random((2, lo.size))
    c = lo + u * (hi - lo)
    return c[0], c[1]


def mutation_probability(generation: int, max_generations: int, initial: float = 0.2,
                         final: float = 0.02) -> float:
    """Per-gene mutation probability, linear from ``initial`` (g = 0) to ``final`` (g = G) [A]."""
    frac = min(max(generation / max_generations, 0.0), 1.0)
    return initial * (1.0 - frac) + final * frac


def nonuniform_mutation(x: np.ndarray, lower: np.ndarray, upper: np.ndarray, generation: int,
                        max_generations: int, probability: float, shape: float,
                        rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Michalewicz non-uniform mutation of the rows of ``x``; returns (mutated copy, mask of mutated genes).

    A gene mutates with ``probability``; it moves towards the upper or the lower
    bound (equally likely) by Delta = d (1 - r^((1 - g/G)^b)), d the distance to that
    bound, r ~ U(0, 1): large steps early, steps shrinking to 0 as g -> G.
    """
    x = np.array(x, dtype=np.float64, copy=True)
    mask = rng.random(x.shape) < probability
    up = rng.random(x.shape) < 0.5
    r = rng.random(x.shape)
    frac = min(max(generation / max_generations, 0.0), 1.0)
    factor = 1.0 - r ** ((1.0 - frac) ** shape)
    lower = np.broadcast_to(lower, x.shape)
    upper = np.broadcast_to(upper, x.shape)
    moved = np.where(up, x + (upper - x) * factor, x - (x - lower) * factor)
    x = np.where(mask, np.clip(moved, lower, upper), x)
    return x, mask
