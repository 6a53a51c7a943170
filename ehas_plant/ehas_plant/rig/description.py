"""One description of a rig: load and validate a rig YAML.

A rig file (``ehas_bringup/config/<rig>.yaml``) has these sections::

    name, description
    timing      -> TimingParams          io -> IOParams
    pump_mode   -> 'vd' | 'fd'
    known       Table 3.1: common to the rig and to every controller model
    identified  {set_name: partial HydraulicModel}, the identified sets (Tables 3.2/3.3)
    rig         model: the emulated rig's true values (over ``known``),
                effects: RigEffects, sensors: SensorParams,
                ageing: AgeingProfile (optional; drift / fault injection, default healthy)
    actuators   [{name: ..., (optional) known/rig overrides, (optional) controller: {gains: {...}}}]
                (a per-valve gain override over section controller's gains: Rig.controller_for)
    controller  type, gains, model set, sign conventions (ControllerSettings); optional gain_sets: one
                gain set per control law, the selected law's the default of gains (resolve_gains)
    demand      amplitude, frequency, cycles (DemandSettings)

The same :class:`Rig` object drives the plant, the controllers, the offline
simulator and the bringup; no value is typed twice.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import re

import yaml

from ..physics.ageing import HEALTHY, AgeingProfile
from ..errors import ConfigError
from .mechanisms import MECHANISM_TYPES, leg_mechanism_from_dict
from .params import HydraulicModel, IOParams, RigEffects, SensorParams, ServoEffects, SupplyParams, TimingParams
from .schema import choice, from_dict, merge, param, to_dict

__all__ = ['Gains', 'GainSets', 'PhaseModes', 'ControllerSettings', 'resolve_gains', 'POLARITY_WIRING', 'DemandSettings', 'Actuator', 'Rig', 'load_rig', 'rig_from_dict',
           'config_dir', 'rig_path', 'available_rigs', 'load_yaml', 'parse_yaml_value']

CONTROLLER_TYPES = ('pi', 'pid', 'cffpi', 'osffpi', 'osffpid')


@dataclass(frozen=True, kw_only=True)
class Gains:
    """Feedback gains (3.1c): v_b = K_P e + K_I int(e) + K_D de/dt."""

    kp: float = param(unit='V/m', doc='proportional gain K_P', ref='sec. 3.6 (180)', minimum=0)
    ki: float = param(0.0, unit='V/(m s)', doc='integral gain K_I', ref='sec. 3.6 (100)', minimum=0)
    kd: float = param(0.0, unit='V s/m', doc='derivative gain K_D (PID rigs only)', ref='sec. 4.4', minimum=0)


@dataclass(frozen=True, kw_only=True)
class GainSets:
    """Section ``controller.gain_sets``: one complete :class:`Gains` per control law, keyed by the law's name
    (:data:`CONTROLLER_TYPES`; any other key is refused). The selected law's set is the default of
    ``controller.gains``, so a rig whose laws were tuned separately (the serial leg: the thesis' RCGA gains of
    PID and OSFFPID, manipulators spec 3.5) runs each law with its own gains: see :func:`resolve_gains`."""

    pi: Gains = None       # type: ignore[assignment]
    pid: Gains = None      # type: ignore[assignment]
    cffpi: Gains = None    # type: ignore[assignment]
    osffpi: Gains = None   # type: ignore[assignment]
    osffpid: Gains = None  # type: ignore[assignment]

    def laws(self) -> list[str]:
        """The laws that have a set, in :data:`CONTROLLER_TYPES` order."""
        return [t for t in CONTROLLER_TYPES if getattr(self, t) is not None]


@dataclass(frozen=True, kw_only=True)
class PhaseModes:
    """Section ``controller.phase_modes``: the control law of each valve in each phase of a plan with phases
    (the quadruped; manipulators spec 3.5, 4.2, 4.5, 8). The plan labels each phase 'pid' (the initialization
    ramp and the hold) or 'selected' (``controller.type``); the laws switch at those boundaries
    (:mod:`ehas_control.laws.phased`, which also hands the integrator over)."""

    transverse_law: str = choice('pid', choices=('pid', 'selected'),
                                 doc="law of the transverse (roll) valves: 'pid' in every phase (they hold their "
                                     "position, spec 3.5, 4.2 [T]) or 'selected' as the others [A]",
                                 ref='manipulators spec 3.5, 4.2, 4.5')
    #: gains of the transverse valves on PID (spec 3.5: not stated; [A] the quadruped's PID set)
    transverse_gains: Gains = None  # type: ignore[assignment]
    ramp_law: str = choice('pid', choices=('pid', 'selected'),
                           doc="law of the lower and upper valves in the phases the plan labels 'pid' (the "
                               "initialization ramp and hold): 'pid' [T] or 'selected'",
                           ref='manipulators spec 3.5, 4.5')
    ramp_gains: str = choice('current_run', choices=('current_run', 'pid_set'),
                             doc="gains of that PID: 'current_run' the selected law's gains ([T] spec 3.5: 'PID "
                                 "only, with the gains of the current run') or 'pid_set' gain_sets.pid",
                             ref='manipulators spec 3.5')
    handover: str = choice('bumpless', choices=('bumpless', 'carry'),
                           doc="at a law switch: 'bumpless' the new law's integral back-calculated so that its "
                               "voltage at the switch tick equals the old law's [A]; 'carry' the feedback state "
                               "copied as it is (the feedforward steps in)", ref='manipulators spec 8')

    def validate(self, path: str = '') -> None:
        if self.transverse_law == 'pid' and self.transverse_gains is None:
            key = (path + '.' if path else '') + 'transverse_gains'
            raise ConfigError(f"missing parameter {key!r}: the transverse valves' PID gains (kp, ki, kd)")


#: how ``./ehas run`` places a rig's nodes (``ehas_bringup.bringup``, README "Arrangements"): a process per node,
#: the rig's nodes in one ``rig_container`` with the recorder its own process, every node in it, or every node but
#: the plant in it (the plant its own process: the emulated physics on the second core)
GRAPH_ARRANGEMENTS = ('process-per-node', 'composed', 'composed-all', 'plant-apart')


@dataclass(frozen=True, kw_only=True)
class GraphSettings:
    """Section ``graph``: how the bringup runs this rig's node graph unless the command line says otherwise."""

    arrangement: str = choice('process-per-node', choices=GRAPH_ARRANGEMENTS,
                              doc="the rig's default --arrangement: 'process-per-node', 'composed', 'composed-all' or "
                                  "'plant-apart' (the quadruped and the serial leg: composed-all; their 1 kHz nodes do "
                                  "not fit two cores as processes, docs/timing.md)")


@dataclass(frozen=True, kw_only=True)
class ControllerSettings:
    """Which control law runs on every valve, and its conventions."""

    type: str = choice(choices=CONTROLLER_TYPES, doc='control law')
    #: per-law gain sets (optional; validated before ``gains``, which they fill in: :func:`resolve_gains`)
    gain_sets: GainSets = None  # type: ignore[assignment]
    #: the gains the selected law runs with: the file's ``controller.gains`` over the law's ``gain_sets`` entry
    gains: Gains = None  # type: ignore[assignment]
    #: per-phase laws of a plan with phases (the quadruped; None elsewhere): :class:`PhaseModes`
    phase_modes: PhaseModes = None  # type: ignore[assignment]
    retraction_signs: str = choice('physical', choices=('physical', 'thesis'),
                                   doc='signs of the retraction leakage/compressibility voltages: '
                                       'physical (derived, default) or thesis (as printed, 3.10b/3.11b/3.4a)')
    min_pump_pressure: float = param(2e6, unit='Pa', doc='guard: floor of the feedforward pump pressure estimate [A, spec 2.1]', minimum=0)
    pressure_margin: float = param(1e4, unit='Pa', doc='guard: radicand / chamber-pressure margin of the feedforward [A, spec 2.1]', minimum=0, exclusive_minimum=True)
    # --- serial leg / quadruped (model_manipulators.md); defaults keep the single cylinder's laws unchanged
    valve_polarity: str = choice('positive_extends', choices=('positive_extends', 'negative_extends'),
                                 doc='valve wiring: V = +u (positive voltage extends, Ch. 3 rig) or V = -u (negative '
                                     'voltage extends, leg/quadruped: v_b = -PID(e)); u = opening, extension-positive',
                                 ref='manipulators spec 0.2')
    feedforward: str = choice('proportional', choices=('proportional', 'servo'),
                              doc='OSFF law of osffpi/osffpid: proportional (Ch. 3 valve, pump curve, 3.6a-3.11b) or '
                                  'servo (zero-lap servo valve at the relief pressure, 4.4, 4.7a-o, 5.7a-c)',
                              ref='manipulators spec 3.4')
    feedback_form: str = choice('plain', choices=('plain', 'filtered'),
                                doc='PID discretisation: plain (backward-difference derivative, no anti-windup, spec 2.1) '
                                    'or filtered (first-order filtered derivative, integrator clamp) [A]',
                                ref='manipulators spec 3.5')
    derivative_filter_time: float = param(5e-3, unit='s', doc='time constant of the derivative filter '
                                          '(feedback_form filtered; 0 = unfiltered) [A]',
                                          ref='manipulators spec 3.5 (5 ms)', minimum=0)
    integrator_clamp: float = param(2.0, unit='V', doc='bound of |K_I int(e dt)| (feedback_form filtered) [A]',
                                    ref='manipulators spec 3.5 (+-2 V)', minimum=0, exclusive_minimum=True)
    leak_ff_mode: str = choice('thesis', choices=('thesis', 'consistent', 'off'),
                               doc='servo leakage voltage: thesis (5.7b,c with leak_ff_coefficient), consistent '
                                   '(exact inverse of the steady plant law minus V_f0, model c_lA, c_lB, c_lc) or off',
                               ref='manipulators spec 3.4(b), 7 V3')
    leak_ff_coefficient: float = param(8.82e-11, unit='m^3/(s Pa^0.5)',
                                       doc='c_l,ff: port-A leakage coefficient of the thesis leakage voltage; port B '
                                           'uses c_l,ff c_vB/c_vA (4.6c) [A]',
                                       ref='manipulators spec 3.4(b) recommendation', minimum=0)
    friction_ff: bool = param(False, unit='1', doc='servo friction-compensating voltage (4.7l-o) on/off, with the '
                              "model's F_c and viscous coefficient", ref='manipulators spec 3.4(c), 7 V6')
    servo_load_force: float = param(0.0, unit='N', doc='F_eff = F_id/f_icp of the servo motive voltage '
                                    '(0 in every experiment)', ref='manipulators spec 3.4(a), 7 V5')
    integral_start: str = choice('zero', choices=('zero', 'holding'),
                                 doc="each valve's feedback integral at the run's start: 'zero' (the loop starts "
                                     "at 0 V and builds the holding voltage itself: bench, leg) or 'holding' [A] "
                                     "(the rig stands under control before the record: the integral starts where "
                                     "the loop gives the plant's rest holding voltage; the quadruped, whose free "
                                     "body falls before a 0 V start's integral builds, docs/quadruped.md)",
                                 ref='manipulators spec 4.2, 4.5')

    def validate(self, path: str = '') -> None:
        if self.gains is None:
            key = (path + "." if path else "") + "gains"
            if self.gain_sets is not None:
                raise ConfigError(f'missing parameter {key!r}: {key[:-len("gains")]}gain_sets has no set for '
                                  f'control law {self.type!r} (it has {self.gain_sets.laws()}); give that law\'s '
                                  f'gains ({key}.kp, ki, kd) or a gain_sets.{self.type} entry')
            raise ConfigError(f'missing parameter {key!r}')


@dataclass(frozen=True, kw_only=True)
class DemandSettings:
    """Sinusoidal demand y_d = a (1 - cos(2 pi f t)) (3.12a)."""

    amplitude: float = param(0.02, unit='m', doc='amplitude a (the demand spans 0..2a)', ref='(3.12a), 20 mm', minimum=0)
    frequency: float = param(1.0, unit='Hz', doc='demand frequency f', ref='Table 3.4', minimum=0, exclusive_minimum=True)
    cycles: float = param(3.0, unit='1', doc='number of cycles run and scored', ref='(3.17a-d), n = 3', minimum=0, exclusive_minimum=True)

    @property
    def duration(self) -> float:
        """Run length n T [s]."""
        return self.cycles / self.frequency


@dataclass(frozen=True, kw_only=True)
class Actuator:
    """One valve-cylinder pair: the true plant and the models its controller may use."""

    name: str
    plant: HydraulicModel
    effects: RigEffects
    sensors: SensorParams
    models: dict[str, HydraulicModel]
    ageing: AgeingProfile = HEALTHY   # rig.ageing: drift / step fault of the true plant (default healthy)
    valve_set: str = ''               # rig.valve_set: the selected rig.valve_sets entry ('' if the rig has none)
    #: actuators[i].controller.gains: this valve's gains over section controller's (validated partial
    #: mapping of Gains fields, e.g. {'kp': 67.5}; empty: the rig's gains). Read through Rig.controller_for.
    gains_override: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True, kw_only=True)
class Rig:
    """A whole rig, validated."""

    name: str
    description: str
    source: str
    timing: TimingParams
    io: IOParams
    pump_mode: str
    actuators: tuple[Actuator, ...]
    controller: ControllerSettings
    demand: DemandSettings
    raw: dict[str, Any]
    #: section ``mechanism``: 'spring_mass' (the bench, default) or 'leg_links'
    mechanism_type: str = 'spring_mass'
    #: the mechanism's description (``ehas_plant.rig.mechanisms.LegMechanism`` for leg_links; None for spring_mass)
    mechanism: Any = None
    #: section ``supply``: the pump shared by all actuators (None: each actuator's own pump and pump_mode, the bench)
    supply: SupplyParams | None = None
    #: section ``graph``: the bringup's defaults for this rig (:class:`GraphSettings`)
    graph: GraphSettings = GraphSettings()
    #: section ``plan``: the task-space motion plan (``ehas_kinematics.plans.foot.FootPlanSettings`` on the leg);
    #: None on the bench, whose actuator demand is section ``demand``
    plan: Any = None

    @property
    def duration(self) -> float:
        """Run length [s]: the plan's settling hold and n T, or the bench demand's n T."""
        return self.plan.run_duration if self.plan is not None else self.demand.duration

    @property
    def score_start(self) -> float:
        """Time [s] from which a run is scored: after the plan's settling hold (0 on the bench)."""
        if self.plan is None:
            return 0.0
        return getattr(self.plan, 'score_start', self.plan.settle_time)   # the quadruped: after its lead-in

    @property
    def frequency(self) -> float:
        """The demand frequency f [Hz] (plan or bench demand)."""
        return self.plan.frequency if self.plan is not None else self.demand.frequency

    @property
    def cycles(self) -> float:
        """The number of demand cycles n run and scored."""
        return self.plan.cycles if self.plan is not None else self.demand.cycles

    def with_options(self, *, controller: str | None = None, frequency: float | None = None,
                     cycles: float | None = None, amplitude: float | None = None,
                     pump_mode: str | None = None, kp: float | None = None,
                     ki: float | None = None, plan: str | None = None) -> Rig:
        """Copy with command-line overrides applied (validated like the file).

        On a rig with a ``plan`` section, ``frequency``, ``cycles`` and ``plan`` (its type) change the
        plan; ``amplitude`` is the bench demand's only."""
        base = self
        if self.plan is not None:
            changes = {k: v for k, v in (('type', plan), ('frequency', frequency), ('cycles', cycles))
                       if v is not None}
            if amplitude is not None:
                raise ConfigError(f'rig {self.name!r} runs a task-space plan: set its size with '
                                  f'--set plan.vertical_stroke=... or plan.circle_radius=..., not --amplitude')
            if changes:
                base = self.with_overrides({f'plan.{k}': v for k, v in changes.items()})
            if frequency is not None and getattr(base.plan, 'type', '') in ('walk_representative', 'static_walk'):
                raise ConfigError(f'rig {self.name!r}: --freq sets the heave\'s frequency (spec 4.2); the '
                                  f'{base.plan.type} plan is timed by --set plan.phase_time=... (spec 4.4, 4.5)')
            frequency = cycles = None
        elif plan is not None:
            raise ConfigError(f'rig {self.name!r} has no task-space plan (section \'plan\'); '
                              f'--plan applies to the leg rigs')
        return base._with_common_options(controller=controller, frequency=frequency, cycles=cycles,
                                         amplitude=amplitude, pump_mode=pump_mode, kp=kp, ki=ki)

    def _with_common_options(self, *, controller, frequency, cycles, amplitude, pump_mode, kp, ki) -> Rig:
        ctl = self.controller
        if controller is not None:
            if controller not in CONTROLLER_TYPES:
                raise ConfigError(f'controller {controller!r}; valid choices are {list(CONTROLLER_TYPES)}')
            if ctl.gain_sets is not None and controller != ctl.type:
                # the new law's own gain set, under the description's explicit controller.gains (--set)
                sec = dict(self.raw.get('controller') or {}, type=controller)
                ctl = from_dict(ControllerSettings, resolve_gains(sec), 'controller')
            else:
                ctl = replace(ctl, type=controller)
        if kp is not None or ki is not None:
            g = ctl.gains
            ctl = replace(ctl, gains=from_dict(Gains, {'kp': g.kp if kp is None else kp,
                                                       'ki': g.ki if ki is None else ki, 'kd': g.kd},
                                               'controller.gains'))
        dem = from_dict(DemandSettings, {
            'amplitude': self.demand.amplitude if amplitude is None else amplitude,
            'frequency': self.demand.frequency if frequency is None else frequency,
            'cycles': self.demand.cycles if cycles is None else cycles}, 'demand')
        mode = self.pump_mode if pump_mode is None else pump_mode
        if mode not in ('vd', 'fd'):
            raise ConfigError(f'pump_mode {mode!r}; valid choices are [\'vd\', \'fd\']')
        # the options go into the description too, so that a later with_overrides (which rebuilds from it)
        # keeps them: e.g. with_options(controller='osffpid').with_overrides({'plan.settle_time': 2})
        said: dict[str, Any] = {}
        if controller is not None:
            said['controller'] = {'type': controller}
        if kp is not None or ki is not None:
            said.setdefault('controller', {})['gains'] = {k: v for k, v in (('kp', kp), ('ki', ki)) if v is not None}
        dem_said = {k: v for k, v in (('amplitude', amplitude), ('frequency', frequency), ('cycles', cycles))
                    if v is not None}
        if dem_said:
            said['demand'] = dem_said
        if pump_mode is not None:
            said['pump_mode'] = pump_mode
        raw = merge(self.raw, said) if said else self.raw
        return check_demand(replace(self, controller=ctl, demand=dem, pump_mode=mode, raw=raw))

    def with_overrides(self, assignments: dict[str, Any], label: str = 'override') -> Rig:
        """Copy with dotted-key overrides of the description merged in and validated like the file,
        e.g. ``{'rig.ageing.fault_leakage_factor': 10.0, 'controller.gains.kp': 500.0}``. An error that
        concerns one of them names it first as given (``label``: ``--set`` from the command line)."""
        if not assignments:
            return self
        tree: dict[str, Any] = {}
        for key, value in assignments.items():
            parts = key.split('.')
            if not key or any(not part for part in parts):
                raise ConfigError(f'override {key!r}: expected a dotted key like rig.ageing.fault_time')
            node = tree
            for part in parts[:-1]:
                node = node.setdefault(part, {})
                if not isinstance(node, dict):
                    raise ConfigError(f'override {key!r} conflicts with another override')
            node[parts[-1]] = value
        try:
            return rig_from_dict(merge(self.raw, tree), source=f'{self.source} + overrides')
        except ConfigError as exc:
            raise ConfigError(_name_override(str(exc), assignments, label)) from None

    def with_effects(self, **changes: float) -> Rig:
        """Copy with RigEffects fields of every actuator replaced (e.g. ``spool_bandwidth=200``),
        validated like the rig file (unknown names, ranges, overlap below the valve's max voltage)."""
        if not changes:
            return self
        acts = []
        for a in self.actuators:
            if not isinstance(a.effects, RigEffects):
                raise ConfigError(f'with_effects: actuator {a.name!r} has no proportional-valve effects')
            eff = from_dict(RigEffects, {**to_dict(a.effects), **changes}, 'rig.effects')
            if eff.overlap_voltage >= a.plant.valve.max_voltage:
                raise ConfigError(f"parameter 'rig.effects.overlap_voltage' = {eff.overlap_voltage:g} V must be "
                                  f'below max_voltage = {a.plant.valve.max_voltage:g} V')
            acts.append(replace(a, effects=eff))
        return replace(self, actuators=tuple(acts))

    def controller_for(self, actuator: Actuator) -> ControllerSettings:
        """The controller settings of one valve: section ``controller`` (with the command-line options) and
        the actuator's own ``controller.gains`` override on top (e.g. thesis 4.7.6: the upper valve's K_P
        only); the rig's settings unchanged when the actuator has none."""
        if not actuator.gains_override:
            return self.controller
        g = from_dict(Gains, {**to_dict(self.controller.gains), **dict(actuator.gains_override)},
                      f'actuators.{actuator.name}.controller.gains')
        return replace(self.controller, gains=g)

    def controller_model(self, actuator: Actuator, controller_type: str | None = None) -> HydraulicModel:
        """The identified model a controller type uses: 'cff' for CFFPI, 'osff' otherwise."""
        kind = controller_type or self.controller.type
        key = 'cff' if kind == 'cffpi' else 'osff'
        if key not in actuator.models:
            raise ConfigError(f'rig {self.name!r} has no identified set {key!r} needed by controller {kind!r}')
        return actuator.models[key]


class _Loader(yaml.SafeLoader):
    """SafeLoader that reads ``2.0e4`` and ``1e-5`` as floats (YAML 1.2 style, like rcl's parser)."""


_Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'''^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+][0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$''', re.X),
    list('-+0123456789.'))


def load_yaml(path: str | Path) -> Any:
    """Parse a YAML file with the float-friendly loader; ConfigError on bad syntax."""
    try:
        return yaml.load(Path(path).read_text(), Loader=_Loader)  # noqa: S506 (SafeLoader subclass)
    except yaml.YAMLError as exc:
        raise ConfigError(f'{str(path)!r} is not valid YAML: {exc}') from exc
    except OSError as exc:
        raise ConfigError(f'cannot read {str(path)!r}: {exc}') from exc


def parse_yaml_value(text: str) -> Any:
    """One value as the rig files read it (``1e-11`` a float, ``true`` a bool); ConfigError on bad syntax."""
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 (SafeLoader subclass)
    except yaml.YAMLError as exc:
        raise ConfigError(f'{text!r} is not a valid YAML value: {exc}') from exc


def config_dir() -> Path:
    """Directory of the shipped rig files (share/ehas_bringup/config, or the source tree)."""
    env = os.environ.get('EHAS_CONFIG_DIR')
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    src = here.parents[3] / 'ehas_bringup' / 'config'
    if src.is_dir():
        return src
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        cand = Path(prefix) / 'share' / 'ehas_bringup' / 'config'
        if cand.is_dir():
            return cand
    raise ConfigError('cannot find the rig configuration directory (set EHAS_CONFIG_DIR)')


def available_rigs() -> list[str]:
    """Names of the shipped rigs."""
    return sorted(p.stem for p in config_dir().glob('*.yaml'))


def rig_path(name_or_path: str) -> Path:
    """Resolve a rig name ('single_cylinder') or a path to its YAML file."""
    p = Path(name_or_path)
    if p.suffix in ('.yaml', '.yml') and p.exists():
        return p.resolve()
    cand = config_dir() / f'{name_or_path}.yaml'
    if cand.exists():
        return cand
    raise ConfigError(f'unknown rig {name_or_path!r}; available rigs are {available_rigs()}')


def resolve_extends(path: Path, _chain: tuple[Path, ...] = ()) -> Any:
    """A rig file's data with its ``extends:`` chain merged in (base first, the file's keys win).

    ``extends: single_cylinder`` (a rig name, or a path relative to the file) lets a variant
    state only what differs from its base, so no value is typed twice. Mappings merge key by
    key; lists (``actuators``) and scalars are replaced whole.
    """
    if path in _chain:
        raise ConfigError(f'{str(path)!r}: extends cycle {" -> ".join(str(p) for p in _chain + (path,))}')
    data = load_yaml(path)
    if not isinstance(data, dict) or 'extends' not in data:
        return data
    base_ref = data['extends']
    if not isinstance(base_ref, str) or not base_ref:
        raise ConfigError(f'{str(path)!r}: extends must name a rig or a YAML path, got {base_ref!r}')
    rel = path.parent / base_ref
    base_path = rel.resolve() if rel.suffix in ('.yaml', '.yml') and rel.exists() else rig_path(base_ref)
    base = resolve_extends(base_path, _chain + (path,))
    if not isinstance(base, dict):
        raise ConfigError(f'{str(base_path)!r} (extended by {str(path)!r}) must be a mapping')
    return merge(base, {k: v for k, v in data.items() if k != 'extends'})


def load_rig(name_or_path: str) -> Rig:
    """Load and validate a rig by name or path (following ``extends:``)."""
    path = rig_path(name_or_path)
    return rig_from_dict(resolve_extends(path), source=str(path))


def _section(data: dict[str, Any], key: str, source: str) -> Any:
    if key not in data:
        raise ConfigError(f'{source}: missing section {key!r}')
    return data[key]


#: the sub-keys of section ``rig`` (and of an actuator's ``rig``)
RIG_SECTION_KEYS = ('model', 'effects', 'sensors', 'ageing', 'valve_sets', 'valve_set')
#: a demand period must span at least this many ticks (the controllers' derivatives and the indices sample it)
MIN_TICKS_PER_PERIOD = 20


def rig_from_dict(data: Any, source: str = '<dict>') -> Rig:
    """Validate a parsed rig description: every key known, every value in range, the demand one the tick
    can represent and the stroke can hold. Errors name the key as the description wrote it
    (``known.bulk_modulus``, not the actuator's resolved ``actuators.cylinder.rig.model.bulk_modulus``)."""
    try:
        return check_demand(_rig_from_dict(data, source))
    except ConfigError as exc:
        raise ConfigError(_as_written(str(exc), data)) from None


def check_demand(rig: Rig) -> Rig:
    """The rig's demand must be one the tick can represent (at least :data:`MIN_TICKS_PER_PERIOD` ticks per
    period) and, on the bench, one every stroke can hold (the sinusoid spans 0..2a); ConfigError naming the
    key otherwise. Returns ``rig``."""
    tick = rig.timing.tick
    key = 'plan.frequency' if rig.plan is not None else 'demand.frequency'
    f = rig.frequency
    if 1.0 / (f * tick) < MIN_TICKS_PER_PERIOD:
        raise ConfigError(f'parameter {key!r} = {f:g} Hz: a period of {1.0 / (f * tick):.3g} ticks at the '
                          f'{tick * 1e3:g} ms tick; at least {MIN_TICKS_PER_PERIOD} are needed '
                          f'(f <= {1.0 / (MIN_TICKS_PER_PERIOD * tick):g} Hz)')
    if rig.plan is None:
        a = rig.demand.amplitude
        for act in rig.actuators:
            stroke = act.plant.cylinder.stroke
            if 2.0 * a > stroke:
                raise ConfigError(f"parameter 'demand.amplitude' = {a:g} m: the demand spans 0..2a = {2 * a:g} m, "
                                  f'beyond the {stroke:g} m stroke of actuator {act.name!r}')
    return rig


def _check_rig_keys(sec: Any, where: str) -> None:
    """Section ``rig`` (or an actuator's ``rig``): only :data:`RIG_SECTION_KEYS`."""
    if sec is None:
        return
    if not isinstance(sec, dict):
        raise ConfigError(f'{where!r}: expected a mapping, got {type(sec).__name__} {sec!r}')
    unknown = sorted(set(sec) - set(RIG_SECTION_KEYS))
    if unknown:
        raise ConfigError(f'{where!r}: unknown key(s) {unknown}; valid keys are {sorted(RIG_SECTION_KEYS)}')
    if 'valve_set' in sec and 'valve_sets' not in sec and where == 'rig':
        raise ConfigError(f"parameter {where + '.valve_set'!r} = {sec['valve_set']!r}: the rig has no "
                          f"'rig.valve_sets' to choose from")


def _has_path(tree: Any, parts: list[str]) -> bool:
    for p in parts:
        if not isinstance(tree, dict) or p not in tree:
            return False
        tree = tree[p]
    return True


def _as_written(message: str, data: Any) -> str:
    """Rename an actuator's resolved key in ``message`` (``actuators.<a>.rig.model.x``) to the key the
    description wrote (``known.x``, ``rig.model.x``, ``actuators.<a>.known.x``, ...): the highest layer of
    the actuator's merge that holds it, else the lowest (where a missing value belongs). The resolved key
    stays in brackets."""
    import re
    if not isinstance(data, dict):
        return message
    m = re.search(r"'actuators\.([^.']+)\.(rig\.(?:model|effects|sensors|ageing)|identified\.[^.']+)((?:\.[^.']+)*)'",
                  message)
    if m is None:
        return message
    name, block, rest = m.group(1), m.group(2), m.group(3).lstrip('.')
    resolved = m.group(0)[1:-1]
    entries = [e for e in (data.get('actuators') or []) if isinstance(e, dict)]
    entry = next((e for e in entries if str(e.get('name')) == name), entries[0] if 'bank' in data and entries
                 else {})
    w = f'actuators.{name}'
    own_rig, rig_sec = entry.get('rig') or {}, data.get('rig') or {}
    if block == 'rig.model':
        vs = own_rig.get('valve_set', rig_sec.get('valve_set')) if isinstance(rig_sec, dict) else None
        layers = []
        if vs is not None:
            layers += [(f'{w}.rig.valve_sets.{vs}', ['rig', 'valve_sets', str(vs)], entry),
                       (f'rig.valve_sets.{vs}', ['rig', 'valve_sets', str(vs)], data)]
        layers += [(f'{w}.rig.model', ['rig', 'model'], entry), ('rig.model', ['rig', 'model'], data),
                   (f'{w}.known', ['known'], entry), ('known', ['known'], data)]
    elif block.startswith('identified.'):
        k = block.split('.', 1)[1]
        layers = [(f'identified.{k}', ['identified', k], data), (f'{w}.known', ['known'], entry),
                  ('known', ['known'], data)]
    else:
        layers = [(f'{w}.{block}', block.split('.'), entry), (block, block.split('.'), data)]
    sub = rest.split('.') if rest else []
    probe = list(sub)
    unknown = re.search(r"unknown key\(s\) \['([^']+)'", message)
    if unknown and m.end() <= unknown.start():
        probe = sub + [unknown.group(1)]
    written = next((prefix for prefix, path, tree in layers if _has_path(tree, path + probe)), layers[-1][0])
    written = '.'.join([written] + sub)
    if written == resolved:
        return message
    return message.replace(f"'{resolved}'", f"'{written}'", 1) + f" [actuator {name!r}: {resolved!r}]"


def _rig_from_dict(data: Any, source: str = '<dict>') -> Rig:
    """Validate a parsed rig description (the keys as each actuator resolves them)."""
    if not isinstance(data, dict):
        raise ConfigError(f'{source}: a rig file must be a mapping, got {type(data).__name__}')
    allowed = {'name', 'description', 'timing', 'io', 'pump_mode', 'known', 'identified', 'rig',
               'actuators', 'controller', 'demand', 'mechanism', 'supply', 'plan', 'bank', 'graph'}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(f'{source}: unknown section(s) {unknown}; valid sections are {sorted(allowed)}')
    known = _section(data, 'known', source)
    identified = _section(data, 'identified', source)
    rig_sec = _section(data, 'rig', source)
    if not isinstance(identified, dict) or not identified:
        raise ConfigError(f'{source}: section \'identified\' must map set names to parameter blocks')
    if not isinstance(rig_sec, dict):
        raise ConfigError(f'{source}: section \'rig\' must be a mapping')
    _check_rig_keys(rig_sec, 'rig')
    acts_raw = _bank_actuators(data, source) if 'bank' in data else _section(data, 'actuators', source)
    if not isinstance(acts_raw, list) or not acts_raw:
        raise ConfigError(f'{source}: \'actuators\' must be a non-empty list')
    supply = None
    if 'supply' in data:
        supply = from_dict(SupplyParams, data['supply'], 'supply')
        # the valves' supply as the controllers' models see it: the shared pump (spec manipulators 3.1 item 2)
        known = merge({'pump': {'displacement': 'fixed', 'nominal_flow': supply.flow,
                                'relief_pressure': supply.relief_pressure}}, known)
    actuators = []
    names = set()
    for i, a in enumerate(acts_raw):
        if not isinstance(a, dict) or 'name' not in a:
            raise ConfigError(f'{source}: actuators[{i}] needs a name')
        name = str(a['name'])
        if name in names:
            raise ConfigError(f'{source}: duplicate actuator name {name!r}')
        names.add(name)
        extra = sorted(set(a) - {'name', 'known', 'rig', 'controller'})
        if extra:
            raise ConfigError(f'{source}: actuators[{i}] ({name!r}) unknown key(s) {extra}')
        gains_override = _gains_override(a.get('controller'), f'actuators.{name}.controller')
        act_known = merge(known, a.get('known'))
        act_rig = merge(rig_sec, a.get('rig'))
        where = f'actuators.{name}'
        _check_rig_keys(a.get('rig'), f'{where}.rig')
        model_data = merge(act_known, act_rig.get('model'))
        valve_set = ''
        if 'valve_sets' in act_rig:
            # spec manipulators 3.3: selectable valve parameter sets (nominal N, calibrated C) over rig.model
            sets = act_rig['valve_sets']
            valve_set = act_rig.get('valve_set')
            if not isinstance(sets, dict) or valve_set not in sets:
                raise ConfigError(f'parameter {where + ".rig.valve_set"!r} = {valve_set!r}; valid choices are '
                                  f'{sorted(sets) if isinstance(sets, dict) else []}')
            model_data = merge(model_data, sets[valve_set])
        plant = from_dict(HydraulicModel, model_data, f'{where}.rig.model')
        effects_cls = ServoEffects if plant.valve.kind == 'zero_lap_servo' else RigEffects
        effects = from_dict(effects_cls, act_rig.get('effects', {}), f'{where}.rig.effects')
        sensors = from_dict(SensorParams, act_rig.get('sensors', {}), f'{where}.rig.sensors')
        _check_relief(plant, effects, where)
        ageing = from_dict(AgeingProfile, act_rig.get('ageing') or {}, f'{where}.rig.ageing')
        models = {k: from_dict(HydraulicModel, merge(act_known, v), f'{where}.identified.{k}')
                  for k, v in identified.items()}
        actuators.append(Actuator(name=name, plant=plant, effects=effects, sensors=sensors, models=models,
                                  ageing=ageing, valve_set=str(valve_set), gains_override=gains_override))
    pump_mode = data.get('pump_mode', 'vd')
    if pump_mode not in ('vd', 'fd'):
        raise ConfigError(f'{source}: pump_mode {pump_mode!r}; valid choices are [\'vd\', \'fd\']')
    mechanism_type, mechanism = _mechanism_section(data.get('mechanism') or {}, actuators, supply, source)
    plan = _plan_section(data.get('plan'), mechanism_type, mechanism, source)
    controller = from_dict(ControllerSettings, resolve_gains(_section(data, 'controller', source)), 'controller')
    _check_phase_modes(controller, mechanism_type, source)
    _check_polarity(actuators, controller.valve_polarity)
    _check_integral_start(controller, mechanism_type)
    return Rig(
        name=str(data.get('name', Path(source).stem)),
        description=str(data.get('description', '')),
        source=source,
        timing=from_dict(TimingParams, data.get('timing', {}), 'timing'),
        io=from_dict(IOParams, data.get('io', {}), 'io'),
        pump_mode=pump_mode,
        actuators=tuple(actuators),
        controller=controller,
        demand=from_dict(DemandSettings, data.get('demand', {}), 'demand'),
        raw=data,
        mechanism_type=mechanism_type,
        mechanism=mechanism,
        supply=supply,
        plan=plan,
        graph=from_dict(GraphSettings, data.get('graph') or {}, 'graph'),
    )


def resolve_gains(sec: Any) -> Any:
    """Section ``controller`` with its ``gains`` resolved for the selected law: the law's
    ``gain_sets`` entry (when the section has one for ``type``) with the section's own ``gains`` key by key on
    top (a partial ``gains``, e.g. ``--set controller.gains.kp=19``, changes those keys only). Without a set
    for the law, ``gains`` stays as written (the single-cylinder rigs: one complete ``gains``). Invalid
    entries are left for :func:`from_dict` to name (``gain_sets`` is validated before ``gains``)."""
    if not isinstance(sec, dict) or not isinstance(sec.get('gain_sets'), dict):
        return sec
    law = sec['gain_sets'].get(sec.get('type')) if isinstance(sec.get('type'), str) else None
    if not isinstance(law, dict):
        return sec
    own = sec.get('gains')
    if own is not None and not isinstance(own, dict):
        return sec                        # from_dict names the bad value
    return {**sec, 'gains': {**law, **(own or {})}}


#: ``ControllerSettings.valve_polarity`` -> the plant's coil wiring ``valve.wiring_sign`` it assumes
#: (manipulators spec 0.2: the opening is u = s_w V; positive_extends is s_w = +1, negative_extends s_w = -1)
POLARITY_WIRING = {'positive_extends': 1, 'negative_extends': -1}


def _check_relief(plant: HydraulicModel, effects: Any, where: str) -> None:
    """A variable pump's relief valve must open above its compensator's cut-in pressure (sec. 2.2, (2.5a)):
    below it the relief would spill the delivery the compensator is meant to hold back."""
    pump = plant.pump
    relief = getattr(effects, 'relief_pressure_vd', None)
    if pump.displacement == 'variable' and relief is not None and pump.cutin_pressure is not None \
            and not relief > pump.cutin_pressure:
        raise ConfigError(f"parameter {where + '.rig.effects.relief_pressure_vd'!r} = {relief:g} Pa must be above "
                          f"the pump's cut-in pressure {where + '.rig.model.pump.cutin_pressure'!r} = "
                          f"{pump.cutin_pressure:g} Pa (the relief would open before the compensator)")


def _check_phase_modes(controller: ControllerSettings, mechanism_type: str, source: str) -> None:
    """``controller.phase_modes`` belongs to a plan with phases (the quadruped), which needs it: without it
    the transverse valves would silently run the selected law (spec 3.5: they are on PID throughout)."""
    if mechanism_type == 'quadruped_body' and controller.phase_modes is None:
        raise ConfigError(f"{source}: missing parameter 'controller.phase_modes' (the quadruped's per-phase laws: "
                          f"transverse_law, transverse_gains, ramp_law, ramp_gains, handover; spec 3.5)")
    if mechanism_type != 'quadruped_body' and controller.phase_modes is not None:
        raise ConfigError(f"parameter 'controller.phase_modes': only a plan with phases has per-phase laws (the "
                          f"quadruped, mechanism quadruped_body); this rig's mechanism is {mechanism_type!r}")


def _check_integral_start(controller: ControllerSettings, mechanism_type: str) -> None:
    """'holding' needs a rest holding voltage, which the coupled plants solve for (``CoupledPlant.rest_state``)."""
    if controller.integral_start == 'holding' and mechanism_type not in ('leg_links', 'quadruped_body'):
        raise ConfigError(f"parameter 'controller.integral_start' = 'holding': only a rig whose plant solves its "
                          f"rest (mechanism leg_links or quadruped_body) has a holding voltage; this rig's "
                          f"mechanism is {mechanism_type!r}")


def _check_polarity(actuators: list[Actuator], polarity: str) -> None:
    """The controllers' valve polarity must be the emulated valves' wiring (spec 0.2): a rig where they
    disagree would run every feedback loop as positive feedback, so it is refused with the reason."""
    want = POLARITY_WIRING[polarity]
    for a in actuators:
        s_w = a.plant.valve.wiring_sign
        if s_w != want:
            said = 'positive' if s_w > 0 else 'negative'
            fix = next(k for k, v in POLARITY_WIRING.items() if v == s_w)
            raise ConfigError(
                f"parameter 'controller.valve_polarity' = {polarity!r} disagrees with the valve wiring of actuator "
                f"{a.name!r}, 'actuators.{a.name}.rig.model.valve.wiring_sign' = {s_w} ({said} coil voltage extends, "
                f"spec 0.2): the controller would drive the valve the wrong way and every feedback loop would run "
                f"as positive feedback; set controller.valve_polarity: {fix} (or the wiring_sign the valve has)")


def _name_override(message: str, assignments: dict[str, Any], label: str) -> str:
    """Prefix an error with the override it concerns (``--set rig.nosuch=1: ...``), if one does."""
    import re
    quoted = re.findall(r"'([^'\s]+)'", message)
    unknown = re.search(r"unknown key\(s\) \[([^\]]*)\]", message)
    extra = re.findall(r"'([^']+)'", unknown.group(1)) if unknown else []
    unknown_keys = {f'{q}.{u}' for q in quoted for u in extra}
    candidates = set(quoted) | unknown_keys
    for key, value in assignments.items():
        if key in candidates or any(c.startswith(key + '.') for c in candidates) \
                or any(key.startswith(c + '.') for c in unknown_keys):
            return f'{label} {key}={value!r}: {message}'
    # the rig was valid before the overrides, so they caused it even where the message names another key
    # (a bore that leaves a dead volume too small): say which
    given = ' '.join(f'{key}={value!r}' for key, value in assignments.items())
    return f'{label} {given}: {message}'


def _gains_override(sec: Any, where: str) -> tuple[tuple[str, float], ...]:
    """``actuators[i].controller``: only ``gains``, a partial mapping of :class:`Gains` fields (each
    validated like section controller's; the control law and its conventions are the rig's)."""
    if sec is None:
        return ()
    if not isinstance(sec, dict) or set(sec) - {'gains'}:
        raise ConfigError(f'{where}: only \'gains\' may be set per actuator (the control law and its conventions '
                          f'are section controller\'s), got {sorted(sec) if isinstance(sec, dict) else sec!r}')
    gains = sec.get('gains')
    if not isinstance(gains, dict) or not gains:
        raise ConfigError(f'{where}.gains: a mapping of kp, ki, kd, got {gains!r}')
    fields = ('kp', 'ki', 'kd')
    unknown = sorted(set(gains) - set(fields))
    if unknown:
        raise ConfigError(f'{where}.gains: unknown parameter(s) {unknown}; valid are {list(fields)}')
    full = from_dict(Gains, {'kp': 0.0, **gains}, f'{where}.gains')   # ranges and types as section controller's
    return tuple((k, float(getattr(full, k))) for k in fields if k in gains)


@dataclass(frozen=True, kw_only=True)
class BankSettings:
    """Section ``bank``: N independent copies of the rig's one actuator (the scaling rig ``bench_bank``, issue 9)."""

    valves: int = param(12, unit='1', doc='number of independent valve-cylinder benches, each with its own valve, '
                        'controller node and channels (valve01, valve02, ...)', minimum=1, maximum=64)


def _bank_actuators(data: dict[str, Any], source: str) -> list[dict[str, Any]]:
    """The actuator list of a bank rig: ``valves`` copies of the base rig's single actuator, renamed valveNN."""
    bank = from_dict(BankSettings, data['bank'] if data['bank'] is not None else {}, 'bank')
    base = data.get('actuators') or [{'name': 'cylinder'}]
    if len(base) != 1:
        raise ConfigError(f'{source}: section \'bank\' copies one actuator; the base lists {len(base)}')
    entry = {k: v for k, v in base[0].items() if k != 'name'}
    return [{'name': f'valve{i + 1:02d}', **entry} for i in range(int(bank.valves))]


def _plan_section(sec: Any, mechanism_type: str, mechanism: Any, source: str) -> Any:
    """Section ``plan``: the leg's foot plan (ehas_kinematics.plans.foot), checked at every tick before start."""
    if sec is None:
        if mechanism_type == 'leg_links':
            raise ConfigError(f'{source}: a leg_links rig needs a section \'plan\' (the foot plan)')
        if mechanism_type == 'quadruped_body':
            raise ConfigError(f'{source}: a quadruped_body rig needs a section \'plan\' (the body and foot plan)')
        return None
    if mechanism_type == 'quadruped_body':
        # spec 4.2-4.5: heave, walk_representative, static_walk (ehas_kinematics.plans.body)
        from ehas_kinematics.plans.body import QuadrupedPlanSettings
        return from_dict(QuadrupedPlanSettings, sec, 'plan')
    if mechanism_type != 'leg_links':
        raise ConfigError(f'{source}: section \'plan\' needs a task-space mechanism (leg_links); '
                          f'this rig\'s demand is section \'demand\'')
    from ehas_kinematics.plans.foot import FootPlanSettings
    return from_dict(FootPlanSettings, sec, 'plan')


def _mechanism_section(sec: Any, actuators: list[Actuator], supply: SupplyParams | None,
                       source: str) -> tuple[str, Any]:
    """Validate section ``mechanism`` against the actuators and the supply (ehas_plant.rig.mechanisms)."""
    if not isinstance(sec, dict):
        raise ConfigError(f'{source}: section \'mechanism\' must be a mapping')
    kind = sec.get('type', 'spring_mass')
    if kind not in MECHANISM_TYPES:
        raise ConfigError(f'parameter \'mechanism.type\' = {kind!r}; valid choices are {list(MECHANISM_TYPES)}')
    kinds = {a.plant.valve.kind for a in actuators}
    if kind == 'spring_mass':
        extra = sorted(set(sec) - {'type'})
        if extra:
            raise ConfigError(f"'mechanism': unknown key(s) {extra} for type spring_mass (its loads are each "
                              f"actuator's cylinder.mass, spring_rate, spring_preload)")
        for a in actuators:
            if a.plant.valve.kind != 'proportional':
                raise ConfigError(f'actuators.{a.name}: the spring_mass mechanism runs the proportional valve kind')
            if not a.plant.cylinder.mass > 0.0:
                raise ConfigError(f"parameter 'actuators.{a.name}.rig.model.cylinder.mass' = "
                                  f'{a.plant.cylinder.mass!r} kg must be > 0 (the spring_mass mechanism\'s mass)')
        if supply is not None:
            raise ConfigError("section 'supply': the spring_mass bench takes each actuator's own pump (pump_mode)")
        return kind, None
    if kind == 'quadruped_body':
        from .quadruped_mechanism import quadruped_mechanism_section
        return kind, quadruped_mechanism_section(sec, actuators, supply)
    # leg_links
    names = tuple(a.name for a in actuators)
    if names != ('lower', 'upper'):
        raise ConfigError(f"actuators {list(names)}: the leg_links mechanism needs ['lower', 'upper'] in this order")
    if kinds != {'zero_lap_servo'}:
        raise ConfigError("the leg_links mechanism runs valves of kind 'zero_lap_servo' (rig.model.valve.kind)")
    for a in actuators:
        if a.plant.friction_model != 'coulomb' or a.plant.leakage_model != 'orifice':
            raise ConfigError(f'actuators.{a.name}: the zero_lap_servo plant runs friction_model coulomb (4.5d, '
                              f'tanh-regularised) and leakage_model orifice (spec 3.2)')
    if supply is None:
        raise ConfigError("missing section 'supply' (the pump shared by the leg's valves)")
    strokes = {a.plant.cylinder.stroke for a in actuators}
    if len(strokes) != 1:
        raise ConfigError(f'the leg\'s cylinders must share one stroke (LegGeometry.stroke), got {sorted(strokes)}')
    return kind, leg_mechanism_from_dict(sec, 'mechanism', stroke=strokes.pop())
