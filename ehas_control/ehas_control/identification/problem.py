"""The identification problem (thesis sec. 3.5): a recording, a decision vector, the cost Is (3.12d).

:class:`IdentificationProblem` binds the recorded voltage and piston position of a PI run
to a base model and a decision vector (3.12b,c) and evaluates Is for candidate vectors;
:func:`make_problem` and :func:`problem_from_run` build it.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ehas_plant.rig.params import HydraulicModel

from .decision import DECISION_VECTORS, DecisionParameter
from .kernel import _batch_cost, _finish, _NONNEGATIVE, _pack_model, _PATH_COLUMN, _POSITIVE, _PP0, _QMAX, _simulate


@dataclass(frozen=True, eq=False)
class IdentificationProblem:
    """The identification problem: a recording, a model structure and a decision vector.

    Build with :func:`problem_from_run` (from a simulator RunData) or
    :func:`make_problem` (from plain arrays, e.g. an MCAP recording).

    Attributes
    ----------
    kind : 'osff' | 'cff' (or a custom label)
    base_model : HydraulicModel giving the known values (Table 3.1) and the model
        structure (friction_model, leakage_model); decision values are overwritten.
    parameters : the decision vector (DecisionParameter rows, with bounds).
    voltage, y_measured : per-tick applied voltage [V] and measured position [m].
    dt : tick [s]. substeps : integration steps per tick. method : 'rk4' (default) or 'euler'
        (explicit Euler, the thesis' ODE1; use substeps=100 for its 1e-5 s step).
    transition_pressure : laminar core of the orifice root [Pa].
    """

    kind: str
    base_model: HydraulicModel
    parameters: tuple[DecisionParameter, ...]
    voltage: np.ndarray
    y_measured: np.ndarray
    dt: float
    substeps: int = 1
    transition_pressure: float = 1.0e5
    method: str = 'rk4'
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        v = np.ascontiguousarray(self.voltage, dtype=np.float64)
        y = np.ascontiguousarray(self.y_measured, dtype=np.float64)
        if v.ndim != 1 or v.shape != y.shape or v.size < 2:
            raise ValueError(f'voltage and y_measured must be 1-D of the same length >= 2, got {v.shape}, {y.shape}')
        if not (np.all(np.isfinite(v)) and np.all(np.isfinite(y))):
            raise ValueError('the recording (voltage, y_measured) holds non-finite samples')
        if not (self.dt > 0.0 and math.isfinite(self.dt)):
            raise ValueError(f'dt = {self.dt!r} s must be positive')
        if int(self.substeps) < 1:
            raise ValueError(f'substeps = {self.substeps!r} must be >= 1')
        if not self.transition_pressure > 0.0:
            raise ValueError('transition_pressure must be positive')
        if self.method not in ('rk4', 'euler'):
            raise ValueError(f'method {self.method!r}: valid are rk4, euler')
        if not self.parameters:
            raise ValueError('empty decision vector')
        for prm in self.parameters:
            if prm.path not in _PATH_COLUMN:
                raise ValueError(f'decision parameter {prm.name!r}: {prm.path!r} is not an identifiable field; '
                                 f'valid are {sorted(_PATH_COLUMN)}')
            if not prm.lower < prm.upper:
                raise ValueError(f'decision parameter {prm.name!r}: lower {prm.lower} must be below upper {prm.upper}')
            for tp in prm.tied:
                if tp not in _PATH_COLUMN:
                    raise ValueError(f'decision parameter {prm.name!r}: tied field {tp!r} is not an identifiable '
                                     f'field; valid are {sorted(_PATH_COLUMN)}')
        paths = [prm.path for prm in self.parameters] + [tp for prm in self.parameters for tp in prm.tied]
        if len(set(paths)) != len(paths):
            raise ValueError(f'a field is set twice by the decision vector (paths and tied fields): {paths}')
        v.setflags(write=False)
        y.setflags(write=False)
        object.__setattr__(self, 'voltage', v)
        object.__setattr__(self, 'y_measured', y)
        object.__setattr__(self, 'substeps', int(self.substeps))
        object.__setattr__(self, '_base', _pack_model(self.base_model, self.transition_pressure))
        object.__setattr__(self, '_cols', np.array([_PATH_COLUMN[prm.path] for prm in self.parameters]))
        base = self._base                                                        # type: ignore[attr-defined]
        ties = []
        for i, prm in enumerate(self.parameters):
            for tp in prm.tied:
                ref = base[_PATH_COLUMN[prm.path]]
                if not ref > 0.0:
                    raise ValueError(f'decision parameter {prm.name!r}: its base value {ref!r} must be positive '
                                     f'to tie {tp!r} to it by ratio')
                ties.append((i, _PATH_COLUMN[tp], base[_PATH_COLUMN[tp]] / ref))
        object.__setattr__(self, '_ties', tuple(ties))

    # -- shape
    @property
    def names(self) -> tuple[str, ...]:
        return tuple(prm.name for prm in self.parameters)

    @property
    def lower(self) -> np.ndarray:
        return np.array([prm.lower for prm in self.parameters])

    @property
    def upper(self) -> np.ndarray:
        return np.array([prm.upper for prm in self.parameters])

    @property
    def dimension(self) -> int:
        return len(self.parameters)

    @property
    def duration(self) -> float:
        """Scored duration n T [s]."""
        return self.dt * len(self.voltage)

    @property
    def quantisation_floor(self) -> float:
        """Is of a perfect model when y is the LVDT reading after a 16-bit +-10 V A/D [m s] (estimate):
        dt * n * LSB/4 with LSB = 20 V / 2^16 over 47.5 V/m (the mean |error| of uniform rounding)."""
        lsb = (20.0 / 65536.0) * 0.200 / 9.5
        return self.duration * lsb / 4.0

    # -- candidates
    def packed(self, X: np.ndarray) -> np.ndarray:
        """Packed model vectors (one row per candidate row of X)."""
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        if X.shape[1] != self.dimension:
            raise ValueError(f'candidates must have {self.dimension} columns ({self.names}), got {X.shape}')
        P = np.repeat(self._base[None, :], X.shape[0], axis=0)   # type: ignore[attr-defined]
        P[:, self._cols] = X                                      # type: ignore[attr-defined]
        for i, col, ratio in self._ties:                          # type: ignore[attr-defined]
            P[:, col] = X[:, i] * ratio
        return _finish(P)

    def model_for(self, x: Sequence[float]) -> HydraulicModel:
        """The candidate as a HydraulicModel (dataclasses.replace of the base model)."""
        x = np.asarray(x, dtype=np.float64).ravel()
        if x.size != self.dimension:
            raise ValueError(f'expected {self.dimension} values ({self.names}), got {x.size}')
        groups: dict[str, dict[str, float]] = {}
        top: dict[str, float] = {}
        cols = {c: path for path, c in _PATH_COLUMN.items()}
        settings = [(prm.path, float(val)) for prm, val in zip(self.parameters, x)]
        settings += [(cols[col], float(x[i] * ratio)) for i, col, ratio in self._ties]   # type: ignore[attr-defined]
        for path, val in settings:
            if '.' in path:
                g, f = path.split('.')
                groups.setdefault(g, {})[f] = val
            else:
                top[path] = val
        m = self.base_model
        kw: dict[str, Any] = {g: replace(getattr(m, g), **fs) for g, fs in groups.items()}
        kw.update(top)
        return replace(m, **kw)

    def _valid_rows(self, P: np.ndarray) -> np.ndarray:
        with np.errstate(invalid='ignore'):
            ok = np.all(np.isfinite(P), axis=1)
            ok &= np.all(P[:, _POSITIVE] > 0.0, axis=1)
            ok &= np.all(P[:, _NONNEGATIVE] >= 0.0, axis=1)
            ok &= P[:, _QMAX] > 0.0
            ok &= P[:, _PP0] > 0.0
        return ok

    def cost(self, X: np.ndarray) -> np.ndarray:
        """Is (3.12d) [m s] of every candidate row of X (n_candidates, dimension); inf, never NaN, for a
        non-finite/non-physical candidate or a simulation that went non-finite."""
        P = self.packed(X)
        out = np.full(P.shape[0], np.inf)
        ok = self._valid_rows(P)
        if np.any(ok):
            c = _batch_cost(np.ascontiguousarray(P[ok]), self.voltage, self.y_measured, self.dt, self.substeps,
                            self.method == 'euler')
            c[~np.isfinite(c)] = np.inf
            out[ok] = c
        return out

    def cost_of_model(self, model: HydraulicModel) -> float:
        """Is of a whole HydraulicModel (e.g. the rig's true plant) on this recording."""
        P = _finish(_pack_model(model, self.transition_pressure)[None, :])
        if not self._valid_rows(P)[0]:
            return math.inf
        c = float(_batch_cost(P, self.voltage, self.y_measured, self.dt, self.substeps,
                            self.method == 'euler')[0])
        return c if math.isfinite(c) else math.inf

    def simulate(self, x: Sequence[float] | HydraulicModel) -> dict[str, np.ndarray]:
        """Open-loop response of one candidate (or model) per tick: t, y, v, p_cap, p_rod, p_pump, q_pump, Is."""
        if isinstance(x, HydraulicModel):
            P = _finish(_pack_model(x, self.transition_pressure)[None, :])
        else:
            P = self.packed(np.asarray(x, dtype=np.float64)[None, :])
        traj = np.full((len(self.voltage), 6), np.nan)
        c = _simulate(P[0], self.voltage, self.y_measured, self.dt, self.substeps, self.method == 'euler', traj)
        cols = ('y', 'v', 'p_cap', 'p_rod', 'p_pump', 'q_pump')
        out = {'t': np.arange(len(self.voltage)) * self.dt}
        out.update({k: traj[:, i].copy() for i, k in enumerate(cols)})
        out['Is'] = np.array(c if math.isfinite(c) else math.inf)
        return out


def make_problem(base_model: HydraulicModel, t: np.ndarray, voltage: np.ndarray, y: np.ndarray, *,
                 kind: str = 'osff', parameters: Sequence[DecisionParameter] | None = None,
                 duration: float | None = None, substeps: int = 1, transition_pressure: float = 1.0e5,
                 method: str = 'rk4', meta: dict[str, Any] | None = None) -> IdentificationProblem:
    """Identification problem from plain per-tick arrays (e.g. read from an MCAP recording).

    ``t`` uniform tick times starting at the run's start from rest at y = 0;
    ``voltage[k]`` the coil voltage applied over [t_k, t_k+1) and ``y[k]`` the position
    measured at t_k. ``duration`` (s) keeps the first round(duration/dt) ticks
    (default: all). ``parameters`` defaults to the decision vector of ``kind``.
    """
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1 or t.size < 2:
        raise ValueError('t must be 1-D with at least 2 samples')
    steps = np.diff(t)
    dt = float(np.median(steps))
    if not dt > 0.0 or np.max(np.abs(steps - dt)) > 1e-6 * dt + 1e-12:
        raise ValueError('t must be uniformly spaced (one sample per tick)')
    n = t.size
    if duration is not None:
        n = int(round(duration / dt))
        if n > t.size or n < 2:
            raise ValueError(f'the recording has {t.size} ticks ({t.size * dt:g} s); {duration:g} s requested')
    if parameters is None:
        if kind not in DECISION_VECTORS:
            raise ValueError(f'kind {kind!r}: valid are {sorted(DECISION_VECTORS)} (or pass parameters=)')
        parameters = DECISION_VECTORS[kind]
    return IdentificationProblem(kind=kind, base_model=base_model, parameters=tuple(parameters),
                                 voltage=np.asarray(voltage, dtype=np.float64)[:n],
                                 y_measured=np.asarray(y, dtype=np.float64)[:n], dt=dt, substeps=substeps,
                                 transition_pressure=transition_pressure, method=method, meta=dict(meta or {}))


def problem_from_run(rig, run, model: str = 'osff', cycles: float = 3, *, actuator: int = 0,
                     substeps: int = 1, transition_pressure: float = 1.0e5, method: str = 'rk4',
                     parameters: Sequence[DecisionParameter] | None = None) -> IdentificationProblem:
    """Identification problem from a simulator :class:`~ehas_bringup.analysis.run_data.RunData` (columns t, coil, y).

    ``model`` selects the identified set of the rig (``actuator.models[model]``) that
    gives the known parameters and the structure, and the decision vector
    (3.12b,c); ``cycles`` of the rig's demand frequency are scored (n = 3).
    """
    if model not in DECISION_VECTORS and parameters is None:
        raise ValueError(f'model {model!r}: valid are {sorted(DECISION_VECTORS)}')
    if rig.pump_mode != 'vd':
        raise ValueError(f'rig {rig.name!r} runs its pump in {rig.pump_mode!r} mode; the identification model '
                         f'is the VD pump (2.5a) (P_ci and Q_c are identified)')
    act = rig.actuators[actuator]
    if model not in act.models:
        raise ValueError(f'rig {rig.name!r} has no identified set {model!r} (has {sorted(act.models)})')
    duration = cycles / rig.demand.frequency
    meta = {'rig': rig.name, 'frequency_hz': rig.demand.frequency, 'cycles': cycles,
            'controller': rig.controller.type}
    return make_problem(act.models[model], run['t'], run['coil'], run['y'], kind=model, parameters=parameters,
                        duration=duration, substeps=substeps, transition_pressure=transition_pressure,
                        method=method, meta=meta)
