"""Decision vectors of the identification (thesis sec. 3.5, (3.12b,c)).

:class:`DecisionParameter` and the CFF (3.12b) and OSFF (3.12c) decision vectors with
the bounds, converged means and SDs of Tables 3.2/3.3 (SI units, ``table_scale`` to print).
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DecisionParameter:
    """One unknown parameter of a decision vector (3.12b,c) with its Table 3.2/3.3 row (SI units).

    ``path`` is the dotted field of :class:`~ehas_plant.rig.params.HydraulicModel`
    (``'friction.coulomb'``). ``table_scale`` converts to the table's printed unit:
    printed = SI / table_scale. ``tied``: further fields that follow this one in the
    base model's ratio (e.g. c_lB = c_lA c_lB0 / c_lA0, keeping the catalogue's 2:1 (A6)):
    one decision variable moves them together. The condition set (:func:`condition_parameters`)
    has no thesis values: its ``thesis_*`` fields are NaN.
    """

    name: str
    path: str
    lower: float
    upper: float
    unit: str
    table_unit: str
    table_scale: float
    thesis_mean: float
    thesis_sd: float
    thesis_sd_percent: float
    tied: tuple[str, ...] = ()


def _dp(name, path, lo, hi, unit, tunit, scale, mean, sd, sdp) -> DecisionParameter:
    return DecisionParameter(name, path, lo * scale, hi * scale, unit, tunit, scale, mean * scale, sd * scale, sdp)


#: OSFF decision vector (3.12c) with the bounds, converged means and SDs of Table 3.3.
OSFF_PARAMETERS: tuple[DecisionParameter, ...] = (
    _dp('Fc', 'friction.coulomb', 45.0, 60.0, 'N', 'N', 1.0, 53.1, 2.75, 5.14),
    _dp('sigma_v', 'friction.viscous', 400.0, 550.0, 'N s/m', 'N s/m', 1.0, 461.6, 14.77, 3.2),
    _dp('V0c', 'cylinder.dead_volume_cap', 3.0, 3.5, 'm^3', '1e-4 m^3', 1e-4, 3.30, 0.115, 3.68),
    _dp('V0r', 'cylinder.dead_volume_rod', 2.8, 3.2, 'm^3', '1e-4 m^3', 1e-4, 3.05, 0.163, 5.25),
    _dp('Qc', 'pump.characteristic_flow', 1.25, 3.45, 'm^3/s', '1e-4 m^3/s', 1e-4, 1.7, 0.172, 8.6),
    _dp('Pci', 'pump.cutin_pressure', 12.0, 13.0, 'Pa', 'MPa', 1e6, 12.8, 0.132, 1.03),
)

#: CFF decision vector (3.12b) with the bounds, converged means and SDs of Table 3.2.
CFF_PARAMETERS: tuple[DecisionParameter, ...] = (
    _dp('Fs', 'friction.static', 70.0, 90.0, 'N', 'N', 1.0, 85.0, 2.85, 3.35),
    _dp('Fc', 'friction.coulomb', 45.0, 60.0, 'N', 'N', 1.0, 55.0, 2.92, 4.69),
    _dp('vs', 'friction.stribeck_velocity', 1.0, 7.0, 'm/s', 'mm/s', 1e-3, 5.17, 0.453, 8.31),
    _dp('sigma_v', 'friction.viscous', 400.0, 550.0, 'N s/m', 'N s/m', 1.0, 482.0, 13.17, 2.73),
    _dp('V0c', 'cylinder.dead_volume_cap', 3.0, 3.5, 'm^3', '1e-4 m^3', 1e-4, 3.40, 0.2437, 7.17),
    _dp('V0r', 'cylinder.dead_volume_rod', 2.8, 3.2, 'm^3', '1e-4 m^3', 1e-4, 3.10, 0.1382, 4.45),
    _dp('Ql0', 'valve.bell_leak_amplitude', 2.5, 4.17, 'm^3/s', '1e-6 m^3/s', 1e-6, 3.72, 0.16, 4.30),
    _dp('Ql1', 'valve.bell_leak_floor', 0.415, 1.25, 'm^3/s', '1e-6 m^3/s', 1e-6, 1.15, 0.00296, 0.257),
    _dp('a_l', 'valve.bell_leak_width', 0.0008, 0.0020, '1', '1', 1.0, 0.0015, 0.00023, 15.33),
    _dp('Pci', 'pump.cutin_pressure', 12.0, 13.0, 'Pa', 'MPa', 1e6, 12.77, 0.153, 1.19),
    _dp('Qc', 'pump.characteristic_flow', 1.25, 3.45, 'm^3/s', '1e-4 m^3/s', 1e-4, 2.50, 0.167, 6.68),
)

DECISION_VECTORS: dict[str, tuple[DecisionParameter, ...]] = {'osff': OSFF_PARAMETERS, 'cff': CFF_PARAMETERS}
