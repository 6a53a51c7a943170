"""Real-coded genetic algorithm (thesis sec. 3.5) and the statistics of its runs (3.12e-g).

:class:`GASettings`, one run (:func:`run_ga`), and :func:`identify`: independent runs in
lockstep with one batched cost call per generation; :class:`IdentificationResult` gives
the mean (3.12f) and SD% (3.12g) over the runs.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .decision import DecisionParameter
from .operators import blx_alpha, fitness_from_cost, mutation_probability, nonuniform_mutation, roulette_select
from .problem import IdentificationProblem


@dataclass(frozen=True)
class GASettings:
    """RCGA settings (thesis sec. 3.5; [A] marks values the thesis does not give)."""

    population: int = 10                 # [T]
    alpha: float = 0.5                   # BLX-alpha [T]
    crossover_threshold: float = 0.6     # pair crossed if U(0,1) > 0.6 [T-R]
    mutation_initial: float = 0.5        # per-gene mutation probability at g = 0 [A]
    mutation_final: float = 0.1          # ... at g = max_generations [A]
    mutation_shape: float = 4.0          # Michalewicz b [A]
    max_generations: int = 100           # [A] (Fig. 3.5 axis ~100)
    window: int = 20                     # termination window, generations [A]
    tolerance: float = 1e-9              # eps, absolute [m s] [A]
    rel_tolerance: float = 1e-3          # eps, relative to the current minimum Is [A]
    elitism: bool = True                 # [A]
    fitness: str = 'rank'                # roulette fitness map: 'rank' (N..1) or 'inverse' (Is^-k) [A]
    fitness_exponent: float = 1.0        # 'inverse': fitness = Is^-exponent [A]

    def __post_init__(self) -> None:
        if self.population < 2 or self.population % 2:
            raise ValueError('population must be an even number >= 2 (pairs)')
        if self.max_generations < 1 or self.window < 1:
            raise ValueError('max_generations and window must be >= 1')
        if self.fitness not in ('inverse', 'rank'):
            raise ValueError(f'fitness {self.fitness!r}: valid are inverse, rank')


@dataclass(frozen=True)
class GAResult:
    """One RCGA run: best vector (SI), its Is [m s], and the minimum Is of every generation (0..g)."""

    best: np.ndarray
    best_cost: float
    history: np.ndarray
    generations: int
    evaluations: int
    converged: bool


class _Run:
    """State of one RCGA run (its own random stream)."""

    def __init__(self, problem: IdentificationProblem, settings: GASettings, seed: Any) -> None:
        self.s = settings
        self.lo = problem.lower
        self.hi = problem.upper
        self.rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        n, d = settings.population, problem.dimension
        self.pop = self.lo + self.rng.random((n, d)) * (self.hi - self.lo)
        self.cost = np.full(n, np.nan)
        self.pending = np.ones(n, dtype=bool)
        self.generation = 0
        self.history: list[float] = []
        self.best = self.pop[0].copy()
        self.best_cost = math.inf
        self.evaluations = 0
        self.done = False
        self.converged = False

    def breed(self) -> None:
        s, rng = self.s, self.rng
        self.generation += 1
        n = s.population
        fit = fitness_from_cost(self.cost, s.fitness, s.fitness_exponent)
        idx = roulette_select(fit, n, rng)
        idx = idx[rng.permutation(n)]                   # 5 random pairs of the selected
        kids = self.pop[idx].copy()
        kid_cost = self.cost[idx].copy()
        for k in range(0, n, 2):
            if rng.random() > s.crossover_threshold:
                kids[k], kids[k + 1] = blx_alpha(kids[k], kids[k + 1], self.lo, self.hi, s.alpha, rng)
                kid_cost[k] = kid_cost[k + 1] = np.nan
        pm = mutation_probability(self.generation, s.max_generations, s.mutation_initial, s.mutation_final)
        kids, mask = nonuniform_mutation(kids, self.lo, self.hi, self.generation, s.max_generations, pm,
                                         s.mutation_shape, rng)
        kid_cost[np.any(mask, axis=1)] = np.nan
        self.pop = kids
        self.cost = kid_cost
        self.pending = np.isnan(kid_cost)

    def accept(self) -> None:
        """After evaluation: elitism, history, termination."""
        s = self.s
        i = int(np.argmin(self.cost))
        if self.cost[i] < self.best_cost:
            self.best_cost = float(self.cost[i])
            self.best = self.pop[i].copy()
        elif s.elitism and self.cost[i] > self.best_cost:
            worst = int(np.argmax(np.where(np.isfinite(self.cost), self.cost, np.inf)))
            self.pop[worst] = self.best
            self.cost[worst] = self.best_cost
        self.history.append(float(np.min(self.cost)))
        g = self.generation
        if g >= s.window:
            old = self.history[g - s.window]
            now = self.history[g]
            if math.isfinite(now) and old - now <= s.tolerance + s.rel_tolerance * now:
                self.done = self.converged = True
        if g >= s.max_generations:
            self.done = True

    def result(self) -> GAResult:
        return GAResult(best=self.best.copy(), best_cost=self.best_cost, history=np.array(self.history),
                        generations=self.generation, evaluations=self.evaluations, converged=self.converged)


def _evaluate(problem: IdentificationProblem, runs: Sequence[_Run]) -> int:
    """Simulate the pending candidates of all ``runs`` in one batched call; return their number."""
    blocks = [r.pop[r.pending] for r in runs]
    sizes = [b.shape[0] for b in blocks]
    total = sum(sizes)
    if total:
        costs = problem.cost(np.concatenate(blocks, axis=0))
        start = 0
        for r, m in zip(runs, sizes):
            r.cost[r.pending] = costs[start:start + m]
            r.evaluations += m
            start += m
    for r in runs:
        r.pending[:] = False
    return total


def _run_lockstep(problem: IdentificationProblem, runs: list[_Run],
                  progress: Callable[[int, int, np.ndarray], Any] | None) -> int:
    evaluations = _evaluate(problem, runs)
    for r in runs:
        r.accept()
    gen = 0
    while True:
        active = [r for r in runs if not r.done]
        if progress is not None:
            progress(gen, len(active), np.array([r.best_cost for r in runs]))
        if not active:
            return evaluations
        for r in active:
            r.breed()
        evaluations += _evaluate(problem, active)
        for r in active:
            r.accept()
        gen += 1


def run_ga(problem: IdentificationProblem, seed: Any = 0, settings: GASettings | None = None) -> GAResult:
    """One RCGA run. ``seed``: int, SeedSequence or Generator (its stream is the run's only randomness)."""
    run = _Run(problem, settings or GASettings(), seed)
    _run_lockstep(problem, [run], None)
    return run.result()


@dataclass(frozen=True)
class IdentificationResult:
    """R independent RCGA runs and their statistics (3.12e-g), SI units.

    ``history[i, g]``: minimum Is of run i at generation g (a run that stopped
    early is padded with its final value); ``convergence``: the minimum over the
    runs per generation. ``sd`` is the population SD (divisor R) and
    ``sd_percent = 100 sd / |mean|`` as printed in Tables 3.2/3.3.
    """

    kind: str
    parameters: tuple[DecisionParameter, ...]
    estimates: np.ndarray
    costs: np.ndarray
    history: np.ndarray
    generations: np.ndarray
    evaluations: int
    wall_time: float
    runs: tuple[GAResult, ...]
    seed: Any

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    @property
    def lower(self) -> np.ndarray:
        return np.array([p.lower for p in self.parameters])

    @property
    def upper(self) -> np.ndarray:
        return np.array([p.upper for p in self.parameters])

    @property
    def mean(self) -> np.ndarray:
        return self.estimates.mean(axis=0)

    @property
    def sd(self) -> np.ndarray:
        return self.estimates.std(axis=0, ddof=0)

    @property
    def sd_percent(self) -> np.ndarray:
        return 100.0 * self.sd / np.abs(self.mean)

    @property
    def convergence(self) -> np.ndarray:
        return self.history.min(axis=0)

    @property
    def candidates_per_second(self) -> float:
        return self.evaluations / self.wall_time if self.wall_time > 0 else math.inf

    def summary(self) -> dict[str, dict[str, float]]:
        """Per parameter: mean, sd, sd_percent, lower, upper (SI) and the thesis mean/sd."""
        return {p.name: {'mean': float(m), 'sd': float(s), 'sd_percent': float(sp), 'lower': p.lower,
                         'upper': p.upper, 'thesis_mean': p.thesis_mean, 'thesis_sd': p.thesis_sd}
                for p, m, s, sp in zip(self.parameters, self.mean, self.sd, self.sd_percent)}

    def table(self) -> str:
        """The result as Table 3.2/3.3 (rows lower, upper, mean, SD, SD%) in the thesis' printed units."""
        heads = [f'{p.name} [{p.table_unit}]' for p in self.parameters]
        sc = np.array([p.table_scale for p in self.parameters])
        rows = [('lower bound', self.lower / sc), ('upper bound', self.upper / sc), ('mean', self.mean / sc),
                ('SD', self.sd / sc), ('SD % of mean', self.sd_percent)]
        w = max(12, *(len(h) + 1 for h in heads))
        lines = [' ' * 14 + ''.join(h.rjust(w) for h in heads)]
        for label, vals in rows:
            lines.append(label.ljust(14) + ''.join(f'{v:.4g}'.rjust(w) for v in vals))
        lines.append(f'{len(self.runs)} runs, {self.evaluations} simulations in {self.wall_time:.1f} s '
                     f'({self.candidates_per_second:.0f} candidates/s); best Is {np.min(self.costs):.4g} m s')
        return '\n'.join(lines)


def identify(problem: IdentificationProblem, runs: int = 50, seed: Any = 0, settings: GASettings | None = None,
             progress: Callable[[int, int, np.ndarray], Any] | None = None) -> IdentificationResult:
    """``runs`` independent RCGA runs, evaluated together (one batched simulation call per generation).

    Run i uses the stream ``SeedSequence(seed).spawn(runs)[i]`` and gives the same
    result as ``run_ga(problem, that_child, settings)``. ``progress(generation,
    active_runs, best_cost_per_run)`` is called once per generation.
    """
    if runs < 1:
        raise ValueError('runs must be >= 1')
    settings = settings or GASettings()
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    children = ss.spawn(runs)
    started = time.perf_counter()
    states = [_Run(problem, settings, np.random.default_rng(c)) for c in children]
    evaluations = _run_lockstep(problem, states, progress)
    wall = time.perf_counter() - started
    results = tuple(s.result() for s in states)
    glen = max(len(r.history) for r in results)
    hist = np.array([np.concatenate([r.history, np.full(glen - len(r.history), r.history[-1])]) for r in results])
    return IdentificationResult(kind=problem.kind, parameters=problem.parameters,
                                estimates=np.array([r.best for r in results]),
                                costs=np.array([r.best_cost for r in results]), history=hist,
                                generations=np.array([r.generations for r in results]), evaluations=evaluations,
                                wall_time=wall, runs=results, seed=seed)
