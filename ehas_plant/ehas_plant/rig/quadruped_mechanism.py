"""Rig-file description of the quadruped's mechanism (``mechanism: {type: quadruped_body}``); no physics here.

The quadruped (thesis 2.4, 2.7, ch. 5; spec manipulators 1.2, 1.4, 2.4, 2.5, 8): a rigid body on four
serial legs, each with a lower, an upper and a transverse (roll) cylinder, the feet on the ground through
stiff contacts. The physics is :mod:`ehas_plant.physics.mechanisms.quadruped_body`.

Section layout::

    mechanism:
      type: quadruped_body
      geometry: {...}        # ehas_kinematics.quadruped.QuadrupedGeometry (leg, transverse, masses, spacings)
      bodies: {...}          # QuadrupedBodies: the inertias [A] (the masses are geometry.masses: one source)
      contact: {...}         # FootContact [A] (spec 8)
      hose: {...}            # HoseTension [A] (spec 1.2), off by default
      gravity: 9.81
      suspended: false       # [A] the body held still for the whole run (the robot hung from a crane)
      follow_plan_suspension: true   # [A] a plan's suspended phases (spec 4.5) on a hoist, lowered over the hold
      hoist_lift: 0.02       # m [A] the body above its standing height while suspended (the feet clear)

Actuators: the twelve of :data:`ehas_kinematics.quadruped.ACTUATOR_NAMES`, in that order (leg-major:
lower_1, upper_1, transverse_1, lower_2, ...).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from .schema import choice, param

__all__ = ['QuadrupedBodies', 'FootContact', 'HoseTension', 'QuadrupedMechanism', 'quadruped_mechanism_from_dict']


@dataclass(frozen=True, kw_only=True)
class QuadrupedBodies:
    """Rotational inertias of the quadruped's bodies and the optional upper-cylinder parts [A].

    The masses (body, and per leg the upper member, lower member, lower cylinder body, lower piston) are
    ``geometry.masses`` (:class:`ehas_kinematics.quadruped.QuadrupedMasses`, spec 1.2, Table 2.2 read as kg),
    the same numbers the kinematics' centre-of-mass estimate uses. The link inertias default to the serial
    leg's slender-rod values m l^2/12 (serial_leg.yaml); the body's to a solid box 0.8 x 0.5 x 0.15 m of the
    default 60 kg (S0 x B x a channel frame's depth [A]).
    """

    body_inertia_x: float = param(1.3625, unit='kg m^2', doc='body inertia about its COM, X axis (roll) [A]: '
                                  '60 kg box (0.5^2 + 0.15^2)/12', ref='spec 1.2, 1.4 [A]', minimum=0)
    body_inertia_y: float = param(3.3125, unit='kg m^2', doc='body inertia about its COM, Y axis (pitch) [A]: '
                                  '60 kg box (0.8^2 + 0.15^2)/12', ref='spec 1.2, 1.4 [A]', minimum=0)
    body_inertia_z: float = param(4.45, unit='kg m^2', doc='body inertia about its COM, Z axis (yaw) [A]: '
                                  '60 kg box (0.8^2 + 0.5^2)/12', ref='spec 1.2, 1.4 [A]', minimum=0)
    upper_member_inertia: float = param(0.03675, unit='kg m^2', doc='upper member M about its COM [A] '
                                        '3.6 x 0.350^2 / 12', minimum=0)
    lower_member_inertia: float = param(0.04602, unit='kg m^2', doc='lower member L about its COM [A] '
                                        '2.5 x 0.470^2 / 12', minimum=0)
    lower_cylinder_body_inertia: float = param(0.01814, unit='kg m^2', doc='lower cylinder body about its COM '
                                               '[A] 2.4 x 0.3012^2 / 12', minimum=0)
    lower_piston_inertia: float = param(0.00302, unit='kg m^2', doc='lower piston + rod about its COM [A] '
                                        '0.4 x 0.3012^2 / 12', minimum=0)
    upper_cylinder_body_mass: float = param(0.0, unit='kg', doc='upper cylinder body (not used by the thesis, '
                                            'spec 7 G4; left out of the COM estimate too)', ref='spec 7 G4',
                                            minimum=0)
    upper_cylinder_body_inertia: float = param(0.0, unit='kg m^2', doc='its inertia about its COM [A]', minimum=0)
    upper_cap_to_body_com: float = param(0.0, unit='m', doc='u_c -> COM of the upper cylinder body along '
                                         'u_c->u_r [A]', minimum=0)
    upper_piston_mass: float = param(0.0, unit='kg', doc='upper piston + rod (spec 7 G4)', ref='spec 7 G4',
                                     minimum=0)
    upper_piston_inertia: float = param(0.0, unit='kg m^2', doc='its inertia about its COM [A]', minimum=0)
    upper_rod_to_piston_com: float = param(0.0, unit='m', doc='u_r -> COM of the upper piston + rod along '
                                           'u_r->u_c [A]', minimum=0)

    def validate(self, path: str = '') -> None:
        """A rigid body's principal inertias obey the triangle inequality (each <= the sum of the others)."""
        from ..errors import ConfigError
        i = (self.body_inertia_x, self.body_inertia_y, self.body_inertia_z)
        for k, name in enumerate(('body_inertia_x', 'body_inertia_y', 'body_inertia_z')):
            if i[k] > i[(k + 1) % 3] + i[(k + 2) % 3] + 1e-12:
                p = f'{path}.' if path else ''
                raise ConfigError(f'parameter {p + name!r} = {i[k]!r} kg m^2 exceeds the sum of the other two '
                                  f'principal inertias (no rigid body has it)')


@dataclass(frozen=True, kw_only=True)
class FootContact:
    """Foot-ground contact at each foot tip [A] (spec 8: stiff springs with damping and friction).

    Normal (push-only): F_n = max(0, k d - c min(d / d_c, 1) Z_f'), d = ground_height - Z_f > 0; the damping
    fades in over the first ``damping_depth`` of penetration so the force is continuous at touchdown.
    Tangential: Coulomb friction regularised by the pad's tangential compliance, a bristle model without
    Stribeck (2-D): the bristle deflection z (X, Y) obeys z' = v_t - alpha s0 |v_t| z / g with
    g = mu (F_n + f_on), and F_t = -w (s0 z + s1 z'), w = min(1, F_n / f_on); z_ss = g / s0 is the deflection
    at which the pad slides. ``friction_model``:

    * 'elastoplastic' (Dupont, Hayward, Armstrong and Altpeter's single-state elastoplastic model, in 2-D):
      alpha = a(|z|) max(0, cos(v_t, z)), a = 0 up to the breakaway deflection z_ba = ``breakaway_ratio`` z_ss,
      1/2 + 1/2 sin(pi (|z| - (z_ss + z_ba)/2) / (z_ss - z_ba)) up to z_ss, 1 beyond: the pad deforms without
      sliding below z_ba and while the bristle unloads (the cosine keeps alpha continuous as v_t turns; in 1-D
      it is the model's sgn(v) = sgn(z) test). A stance foot whose tangential load stays below
      ``breakaway_ratio`` mu F_n does not slide, however the load varies.
    * 'lugre' (alpha = 1 always, the LuGre kind): a foot sticks at v_t = 0, but every movement of a loaded
      pad slides a fraction |F_t| / (mu F_n) of it: under a slowly varying load a stance foot drifts (a known
      property of LuGre, the reason for the elastoplastic model; docs/quadruped.md measures it on the walk).

    A loaded foot slides at |F_t| -> mu F_n; the force fades in and out with the normal force, so it is
    continuous at touchdown and lift-off. A foot above the ground (d <= 0) carries nothing; its bristle relaxes
    while it moves.
    """

    stiffness: float = param(1.0e6, unit='N/m', doc='normal stiffness k per foot [A]', ref='spec 8',
                             minimum=0, exclusive_minimum=True)
    damping: float = param(2.0e3, unit='N s/m', doc='normal damping c per foot [A]', ref='spec 8', minimum=0)
    damping_depth: float = param(1.0e-4, unit='m', doc='penetration d_c over which the damping fades in [A] '
                                 '(continuous force at touchdown)', minimum=0, exclusive_minimum=True)
    friction_coefficient: float = param(0.8, unit='', doc='Coulomb friction mu of the rubber pad on the floor [A]',
                                        ref='spec 1.1 (rubber pad), 8', minimum=0)
    tangential_stiffness: float = param(1.0e5, unit='N/m', doc='s0, the pad\'s tangential (bristle) stiffness '
                                        '[A]', minimum=0, exclusive_minimum=True)
    tangential_damping: float = param(300.0, unit='N s/m', doc='s1, the bristles\' damping [A]', minimum=0)
    friction_model: str = choice('elastoplastic', choices=('elastoplastic', 'lugre'),
                                 doc="bristle law: 'elastoplastic' (no sliding below the breakaway "
                                     "deflection) or 'lugre' (alpha = 1: drifts under a varying load) [A]")
    breakaway_ratio: float = param(0.25, unit='1', doc='z_ba / z_ss of the elastoplastic law: the share of the '
                                   'friction limit mu F_n up to which the pad deforms without sliding [A] (the '
                                   'thesis does not characterise its pads; the static walk\'s slip is the same '
                                   'at 0.25-0.75, and 0.25 keeps the RK4 step\'s error at touchdown at 0.28 um '
                                   'against 1.27 um at 0.5: docs/quadruped_plant.md, "Contact")',
                                   minimum=0, maximum=0.95)
    friction_onset_force: float = param(10.0, unit='N', doc='f_on: the friction fades in over the first f_on of '
                                        'normal force, and g = mu (F_n + f_on) keeps the bristle law finite in '
                                        'swing [A]', minimum=0, exclusive_minimum=True)
    ground_height: float = param(0.0, unit='m', doc='ground Z in {W} (the rest feet stand at Z = 0, spec 0.3)')


@dataclass(frozen=True, kw_only=True)
class HoseTension:
    """Hose-tension disturbance on the body [A] (spec 1.2: slowly varying, 0-50 N per axis; off by default).

    F_k(t) = A_k (1 + sum_i w_i sin(2 pi f r_i t + phi_ik)) / 2 for each axis k = X, Y, Z, weights
    w = (0.5, 0.3, 0.2), frequency ratios r = (1, 1.618, 2.718), phases phi_ik uniform from ``seed``: a smooth
    force in [0, A_k] (A_k < 0 pulls the other way), applied at the body centre C and held over each tick.
    """

    enabled: bool = param(False, unit='', doc='apply the hose tension')
    amplitude_x: float = param(50.0, unit='N', doc='A_X: the force spans 0..A_X along X [A]', ref='spec 1.2')
    amplitude_y: float = param(50.0, unit='N', doc='A_Y [A]', ref='spec 1.2')
    amplitude_z: float = param(-50.0, unit='N', doc='A_Z [A] (negative: the hoses hang down on the body)',
                               ref='spec 1.2')
    frequency: float = param(0.05, unit='Hz', doc='base frequency f of the variation [A] ("slowly varying")',
                             minimum=0)
    seed: int = param(20240610, unit='', doc='phase seed')


@dataclass(frozen=True, kw_only=True)
class QuadrupedMechanism:
    """The quadruped as a mechanism: geometry (QuadrupedGeometry), inertias, contacts, hose, gravity."""

    geometry: Any
    bodies: QuadrupedBodies = QuadrupedBodies()
    contact: FootContact = FootContact()
    hose: HoseTension = HoseTension()
    gravity: float = param(9.81, unit='m/s^2', doc='gravitational acceleration g (along -Z)', minimum=0)
    suspended: bool = param(False, unit='', doc='[A] the body held still in the air (a crane, spec 4.5 '
                            'initialisation): only the legs move, the feet free')
    follow_plan_suspension: bool = param(True, unit='', doc='[A] a plan that starts suspended (the walks, spec '
                                         "4.5) holds the body on a hoist through its initialization ramp, lowers "
                                         'it onto the feet over the hold ("by hand") and releases it at the end '
                                         'of the hold; false: the robot stands from t = 0 whatever the plan says',
                                         ref='spec 4.5')
    hoist_lift: float = param(0.02, unit='m', doc='[A] how far above the anchor height z_a the hoist holds the body '
                              'during the initialization ramp (the feet clear of the ground, spec 4.5 "suspended in '
                              'the air")', ref='spec 4.5', minimum=0)


def quadruped_mechanism_from_dict(data: Any, path: str = 'mechanism', stroke: float | None = None) -> QuadrupedMechanism:
    """Build a :class:`QuadrupedMechanism`; the legs' and transverse cylinders' ``stroke`` default to ``stroke``."""
    from ehas_kinematics.quadruped import QuadrupedGeometry

    from ..errors import ConfigError
    from .schema import from_dict
    if not isinstance(data, dict):
        raise ConfigError(f'{path!r}: expected a mapping, got {type(data).__name__}')
    keys = {'type', 'geometry', 'bodies', 'contact', 'hose', 'gravity', 'suspended', 'follow_plan_suspension',
            'hoist_lift'}
    extra = sorted(set(data) - keys)
    if extra:
        raise ConfigError(f'{path!r}: unknown key(s) {extra}; valid keys are {sorted(keys)}')
    geo = dict(data.get('geometry') or {})
    if stroke is not None:
        for sub in ('leg', 'transverse'):
            block = dict(geo.get(sub) or {})
            if 'stroke' in block and abs(float(block['stroke']) - stroke) > 1e-12:
                raise ConfigError(f"parameter '{path}.geometry.{sub}.stroke' = {block['stroke']} m differs from "
                                  f"the cylinders' stroke {stroke} m")
            block.setdefault('stroke', stroke)
            geo[sub] = block
    geometry = from_dict(QuadrupedGeometry, geo, f'{path}.geometry')
    bodies = from_dict(QuadrupedBodies, data.get('bodies') or {}, f'{path}.bodies')
    contact = from_dict(FootContact, data.get('contact') or {}, f'{path}.contact')
    hose = from_dict(HoseTension, data.get('hose') or {}, f'{path}.hose')
    scalars = from_dict(QuadrupedMechanism, {'geometry': None, **{k: data[k] for k in (
        'gravity', 'suspended', 'follow_plan_suspension', 'hoist_lift') if k in data}}, path)
    return replace(scalars, geometry=geometry, bodies=bodies, contact=contact, hose=hose)


def quadruped_mechanism_section(sec: Any, actuators, supply) -> QuadrupedMechanism:
    """Section ``mechanism`` of type quadruped_body checked against the rig's actuators and supply."""
    from ehas_kinematics.quadruped import ACTUATOR_NAMES

    from ..errors import ConfigError
    names = tuple(a.name for a in actuators)
    if names != ACTUATOR_NAMES:
        raise ConfigError(f'actuators {list(names)}: the quadruped_body mechanism needs {list(ACTUATOR_NAMES)} in '
                          f'this order')
    if {a.plant.valve.kind for a in actuators} != {'zero_lap_servo'}:
        raise ConfigError("the quadruped_body mechanism runs valves of kind 'zero_lap_servo' (rig.model.valve.kind)")
    for a in actuators:
        if a.plant.friction_model != 'coulomb' or a.plant.leakage_model != 'orifice':
            raise ConfigError(f'actuators.{a.name}: the zero_lap_servo plant runs friction_model coulomb (4.5d, '
                              f'tanh-regularised) and leakage_model orifice (spec 3.2)')
    if supply is None:
        raise ConfigError("missing section 'supply' (the pump shared by the quadruped's twelve valves)")
    strokes = {a.plant.cylinder.stroke for a in actuators}
    if len(strokes) != 1:
        raise ConfigError(f"the quadruped's cylinders must share one stroke, got {sorted(strokes)}")
    return quadruped_mechanism_from_dict(sec, 'mechanism', stroke=strokes.pop())
