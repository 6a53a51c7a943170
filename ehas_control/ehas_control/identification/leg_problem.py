"""Friction identification of the serial leg (thesis sec. 4.6, spec manipulators 3.7): problem and cost.

Experiment (spec 3.7): a PID run of the leg on a foot plan (the identification demand of spec 3.7 is
not stated for the leg; [A] the vertical reciprocation (4.9a) at 0.5 Hz, the plan the thesis tuned its
gains on, spec 4.1), whose recorded coil voltages are replayed open loop into the actuator model of
:mod:`.leg_kernel`; the cost is I_s = int |y_p - y| dt over the scored window, summed over the
actuators [m s] (3.12d's form, as on the bench; spec 3.7's (1/T) normalisation divides it by the
window length T, which changes no ranking; :attr:`LegIdentificationProblem.duration`).

What the model knows and what it is told
----------------------------------------
* **Known values** (``known``): ``'rig'`` (default) the valve coefficients c_vA, c_vB, edge leakage
  c_lA, c_lB, piston leakage c_lc, areas and stroke of each actuator's true (emulated) model -- the
  thesis takes the valve data from the catalogue and identifies friction only, so the premise is that
  they are known; giving the model the rig's values isolates what the model's structure does to the
  friction estimate. ``'controller'``: the controllers' model (``identified.osff``: set C valve gain,
  no piston leak) -- the model then lacks the rig's c_lc and friction absorbs it.
* **Supply** P_p = ``supply_pressure`` (default the relief setting, spec 3.1 item 2).
* **Friction law** F_c tanh(v / v_f) + alpha_v v, ``friction_velocity`` v_f (default 1 mm/s, spec 3.2).
* **Loads** (``loads``): the rod forces that move the links along the *recorded* strokes, from the
  leg's inverse dynamics (4.2a-i in the form spec 2.7 recommends, through the rig file's link geometry
  and masses: :func:`ehas_plant.physics.mechanisms.leg_links.leg_accelerations` is affine in the forces, so
  F = A^-1 (y'' - b)), with y', y'' from a Savitzky-Golay fit (cubic, ``derivative_window`` [A] 51 ms)
  of the measured strokes -- ``'dynamic'`` (default: weights and link inertia, the thesis' Ch. 4
  dynamic model with the suspended loads), ``'static'`` (weights only, y' = y'' = 0: spec 2.7's inverse
  statics), ``'none'`` (F = 0).
* **Start**: each actuator from the smoothed recorded stroke at the window's start (the leg starts at
  mid-stroke, not at y = 0 as the bench).
* **Window**: the plan after the rig's settle time (the rest pose held under PID first is not scored),
  ``cycles`` plan cycles (default the recording's).

Decision vectors (``sharing``): ``'shared'`` (default) one (F_c, alpha_v) for both cylinders -- the
thesis reports one pair (22.5 N, 259.5 N s/m) for the two identical new servo cylinders, and one pair
fitted on both actuators' records halves the estimate's variance; ``'per_actuator'`` (F_c, alpha_v) of
each actuator (4 parameters; the costs separate). Bounds [A] (:data:`LEG_FRICTION_BOUNDS`): the thesis
gives none for the leg.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .decision import DecisionParameter
from .leg_kernel import batch_cost, simulate_actuator

LOADS = ('dynamic', 'static', 'none')
SHARING = ('shared', 'per_actuator')
KNOWN = ('rig', 'controller')


@dataclass(frozen=True)
class LegFrictionBounds:
    """Search bounds of the leg's friction [A] (the thesis gives none for Ch. 4): about 0.2-3x its
    identified F_c 22.5 N and alpha_v 259.5 N s/m (spec 3.3)."""

    coulomb: tuple[float, float] = (5.0, 70.0)        # N
    viscous: tuple[float, float] = (50.0, 800.0)      # N s/m


LEG_FRICTION_BOUNDS = LegFrictionBounds()
#: thesis values (spec 3.3; 4.5d, 'N-s/mm' read as N s/m): no SD is reported for the leg
THESIS_COULOMB = 22.5
THESIS_VISCOUS = 259.5


def leg_friction_parameters(actuators: Sequence[str], sharing: str = 'shared',
                            bounds: LegFrictionBounds = LEG_FRICTION_BOUNDS) -> tuple[DecisionParameter, ...]:
    """The decision vector: (F_c, alpha_v) shared, or per actuator ('<name>.friction.coulomb', ...)."""
    if sharing not in SHARING:
        raise ValueError(f'sharing {sharing!r}: valid are {list(SHARING)}')

    def pair(prefix: str, tag: str) -> list[DecisionParameter]:
        return [DecisionParameter(f'Fc{tag}', f'{prefix}friction.coulomb', *bounds.coulomb, 'N', 'N', 1.0,
                                  THESIS_COULOMB, math.nan, math.nan),
                DecisionParameter(f'alpha_v{tag}', f'{prefix}friction.viscous', *bounds.viscous, 'N s/m', 'N s/m',
                                  1.0, THESIS_VISCOUS, math.nan, math.nan)]
    if sharing == 'shared':
        return tuple(pair('', ''))
    return tuple(p for a in actuators for p in pair(f'{a}.', f'_{a}'))


@dataclass(frozen=True, eq=False)
class LegIdentificationProblem:
    """The leg's friction identification: recorded coil voltages and strokes of each actuator, the rod
    loads along the recorded motion, the model rows, and the decision vector (module docstring).

    Arrays are (n_actuators, n_ticks). ``rows`` the packed servo rows (known values) of the model,
    ``supply_pressure`` per actuator [Pa], ``y0`` the model's start strokes [m].
    """

    kind: str
    parameters: tuple[DecisionParameter, ...]
    actuators: tuple[str, ...]
    sharing: str
    rows: np.ndarray
    supply_pressure: np.ndarray
    coil: np.ndarray
    y_measured: np.ndarray
    load: np.ndarray
    y0: np.ndarray
    dt: float
    base_model: Any
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.actuators)
        for name in ('coil', 'y_measured', 'load'):
            a = np.ascontiguousarray(getattr(self, name), dtype=np.float64)
            if a.ndim != 2 or a.shape[0] != n or a.shape[1] < 2 or not np.all(np.isfinite(a)):
                raise ValueError(f'{name}: expected a finite ({n}, n_ticks >= 2) array, got {a.shape}')
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if not (self.coil.shape == self.y_measured.shape == self.load.shape):
            raise ValueError('coil, y_measured and load must have the same shape')
        object.__setattr__(self, 'rows', np.ascontiguousarray(self.rows, dtype=np.float64))
        object.__setattr__(self, 'supply_pressure', np.ascontiguousarray(self.supply_pressure, dtype=np.float64))
        object.__setattr__(self, 'y0', np.ascontiguousarray(self.y0, dtype=np.float64))
        if self.sharing not in SHARING:
            raise ValueError(f'sharing {self.sharing!r}: valid are {list(SHARING)}')
        expect = 2 if self.sharing == 'shared' else 2 * n
        if len(self.parameters) != expect:
            raise ValueError(f'{self.sharing} friction needs {expect} decision parameters, got {len(self.parameters)}')
        if not self.dt > 0.0:
            raise ValueError('dt must be positive')

    # -- the shape the optimisers and reports use (as IdentificationProblem)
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
    def dimension(self) -> int:
        return len(self.parameters)

    @property
    def duration(self) -> float:
        """Scored window T [s]."""
        return self.dt * self.coil.shape[1]

    @property
    def quantisation_floor(self) -> float:
        """Is of a perfect model when y is the LVDT reading after the 16-bit +-10 V A/D [m s] (estimate):
        per actuator dt * n * LSB/4, LSB = 20 V / 2^16 over the LVDT's V/m (``meta['lvdt_gain']``)."""
        lsb = (20.0 / 65536.0) / self.meta.get('lvdt_gain', 50.0)
        return len(self.actuators) * self.duration * lsb / 4.0

    def friction(self, X: np.ndarray) -> np.ndarray:
        """(n_candidates, n_actuators, 2) friction (F_c, alpha_v) of the candidate rows of X."""
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        if X.shape[1] != self.dimension:
            raise ValueError(f'candidates must have {self.dimension} columns ({self.names}), got {X.shape}')
        n = len(self.actuators)
        if self.sharing == 'shared':
            return np.ascontiguousarray(np.repeat(X[:, None, :], n, axis=1))
        return np.ascontiguousarray(X.reshape(X.shape[0], n, 2))

    def actuator_costs(self, X: np.ndarray) -> np.ndarray:
        """Is [m s] of every candidate row of X per actuator (n_candidates, n_actuators); inf where invalid."""
        fr = self.friction(X)
        out = np.full(fr.shape[:2], np.inf)
        ok = np.all(np.isfinite(fr) & (fr >= 0.0), axis=(1, 2))
        if np.any(ok):
            c = batch_cost(self.rows, np.ascontiguousarray(fr[ok]), self.supply_pressure, self.coil, self.load,
                           self.y_measured, self.y0, self.dt)
            c[~np.isfinite(c)] = np.inf
            out[ok] = c
        return out

    def cost(self, X: np.ndarray) -> np.ndarray:
        """Is (3.12d) summed over the actuators [m s] of every candidate row of X; inf, never NaN."""
        return self.actuator_costs(X).sum(axis=1)

    def simulate(self, x: Sequence[float]) -> dict[str, Any]:
        """Open-loop replay of one candidate: per actuator t, y, v, p_cap, p_rod and Is."""
        fr = self.friction(np.asarray(x, dtype=np.float64)[None, :])[0]
        n = self.coil.shape[1]
        out: dict[str, Any] = {'t': np.arange(n) * self.dt}
        for i, name in enumerate(self.actuators):
            traj = np.full((n, 4), np.nan)
            c = simulate_actuator(self.rows[i], fr[i, 0], fr[i, 1], self.supply_pressure[i], self.coil[i],
                                  self.load[i], self.y_measured[i], self.y0[i], self.dt, traj)
            out[name] = {k: traj[:, j].copy() for j, k in enumerate(('y', 'v', 'p_cap', 'p_rod'))}
            out[name]['Is'] = float(c) if math.isfinite(c) else math.inf
        return out

    def true_values(self, rig) -> np.ndarray:
        """The rig's true friction in the order of the decision vector (NaN where the rig's friction law
        is not Coulomb + viscous, 4.5d). Shared: the actuators' mean (they are equal on the leg rigs)."""
        vals = []
        for a in rig.actuators:
            f = a.plant.friction
            ok = a.plant.friction_model == 'coulomb'
            vals.append((f.coulomb if ok else math.nan, f.viscous if ok else math.nan))
        arr = np.array(vals)
        if self.sharing == 'shared':
            return arr.mean(axis=0)
        return arr.ravel()


def leg_loads(rig, y: np.ndarray, v: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """Rod forces (n_act, n) that move the leg's links along strokes y with rates v and accelerations acc
    (each (n_act, n)): the inverse dynamics through the plant's mechanism (module docstring)."""
    from ehas_plant.physics.mechanisms.leg_links import leg_accelerations, pack_leg_mechanism
    mech = rig.mechanism
    mp = pack_leg_mechanism(mech.geometry.pack(), mech, mech.geometry.rest_foot()[1] - mech.floor.clearance)
    na, n = y.shape
    pts = np.empty((11, 2))
    out = np.empty((na, n))
    a_out = np.empty(na)
    f = np.zeros(na)
    A = np.empty((na, na))
    for k in range(n):
        yk = np.ascontiguousarray(y[:, k])
        vk = np.ascontiguousarray(v[:, k])
        f[:] = 0.0
        leg_accelerations(mp, yk, vk, f, a_out, pts)
        b = a_out.copy()
        for j in range(na):
            f[:] = 0.0
            f[j] = 1.0
            leg_accelerations(mp, yk, vk, f, a_out, pts)
            A[:, j] = a_out - b
        out[:, k] = np.linalg.solve(A, acc[:, k] - b)
    return out


def leg_problem_from_run(rig, run, *, sharing: str = 'shared', cycles: float | None = None,
                         loads: str = 'dynamic', known: str = 'rig', supply_pressure: float | None = None,
                         friction_velocity: float = 1.0e-3, derivative_window: float = 0.051,
                         parameters: Sequence[DecisionParameter] | None = None) -> LegIdentificationProblem:
    """The leg's friction identification problem from a RunData of a leg rig (simulator or ``load_run``):
    columns ``<act>/coil`` (applied coil voltage, held over the tick) and ``<act>/y`` (LVDT stroke).
    Options as in the module docstring."""
    from scipy.signal import savgol_filter

    from ehas_plant.physics.actuator import A_VF, pack_servo_actuator

    if rig.mechanism_type != 'leg_links' or rig.plan is None:
        raise ValueError(f'rig {rig.name!r} is not a leg (mechanism {rig.mechanism_type!r})')
    if loads not in LOADS:
        raise ValueError(f'loads {loads!r}: valid are {list(LOADS)}')
    if known not in KNOWN:
        raise ValueError(f'known {known!r}: valid are {list(KNOWN)}')
    if not friction_velocity > 0.0:
        raise ValueError('friction_velocity must be positive')
    names = tuple(a.name for a in rig.actuators)
    t = np.asarray(run['t'], dtype=np.float64)
    dt = float(np.median(np.diff(t)))
    plan = rig.plan
    cycles = plan.cycles if cycles is None else float(cycles)
    if not cycles > 0.0:
        raise ValueError('cycles must be positive')
    k0 = int(round(plan.settle_time / dt))
    n = int(round(cycles / plan.frequency / dt))
    if k0 + n > t.size:
        raise ValueError(f'the recording has {t.size} ticks ({t.size * dt:g} s); the window '
                         f'{plan.settle_time:g} s + {cycles:g} cycles at {plan.frequency:g} Hz needs {(k0 + n) * dt:g} s')
    win = max(5, int(round(derivative_window / dt)) | 1)
    y_all = np.array([np.asarray(run[f'{a}/y'], dtype=np.float64) for a in names])
    coil = np.array([np.asarray(run[f'{a}/coil'], dtype=np.float64)[k0:k0 + n] for a in names])
    ys = savgol_filter(y_all, win, 3, axis=1)[:, k0:k0 + n]
    if loads == 'dynamic':
        vs = savgol_filter(y_all, win, 3, deriv=1, delta=dt, axis=1)[:, k0:k0 + n]
        acs = savgol_filter(y_all, win, 3, deriv=2, delta=dt, axis=1)[:, k0:k0 + n]
        load = leg_loads(rig, ys, vs, acs)
    elif loads == 'static':
        load = leg_loads(rig, ys, np.zeros_like(ys), np.zeros_like(ys))
    else:
        load = np.zeros_like(ys)
    rows, pps = [], []
    for a in rig.actuators:
        model = a.plant if known == 'rig' else rig.controller_model(a, 'osffpid')
        row = pack_servo_actuator(model, a.effects)
        row[A_VF] = friction_velocity
        rows.append(row)
        pps.append(rig.supply.relief_pressure if supply_pressure is None else float(supply_pressure))
    if parameters is None:
        parameters = leg_friction_parameters(names, sharing)
    sensors = rig.actuators[0].sensors
    gain = (sensors.lvdt_voltage_max - sensors.lvdt_voltage_min) / sensors.lvdt_range
    meta = {'rig': rig.name, 'plan': plan.type, 'frequency_hz': plan.frequency, 'cycles': cycles,
            'controller': rig.controller.type, 'window_start_s': k0 * dt, 'loads': loads, 'known': known,
            'friction_velocity': friction_velocity, 'derivative_window_s': win * dt,
            'supply_pressure_pa': pps[0], 'lvdt_gain': gain}
    return LegIdentificationProblem(kind='leg_friction', parameters=tuple(parameters), actuators=names,
                                    sharing=sharing, rows=np.array(rows), supply_pressure=np.array(pps),
                                    coil=coil, y_measured=y_all[:, k0:k0 + n], load=load, y0=ys[:, 0], dt=dt,
                                    base_model=rig.actuators[0].plant, meta=meta)

