"""Position demand of the thesis experiments: the raised-cosine sinusoid (3.12a).

    y_d(t) = a sin(2 pi f t + 3 pi/2) + a = a (1 - cos(w t)),   w = 2 pi f      (3.12a)

with the analytic derivatives used by the feedforward controllers (spec 2.1)::

    y_d'   =  a w   sin(w t)
    y_d''  =  a w^2 cos(w t)
    y_d''' = -a w^3 sin(w t)

The demand starts at rest at y_d = 0, extends during the first half cycle
(0 -> 2a) and retracts during the second. SI units: metres and seconds.

:meth:`SinusoidDemand.sample_array` is bit-identical to :meth:`SinusoidDemand.sample`
(it loops over it), so a controller fed from a precomputed table behaves exactly
like one fed tick by tick. No ROS dependency.
"""
from __future__ import annotations

import math

import numpy as np

from ehas_plant.errors import ConfigError, SimulationError

__all__ = ['SinusoidDemand']


class SinusoidDemand:
    """Raised-cosine sinusoid y_d = a (1 - cos 2 pi f t) and its derivatives (3.12a).

    Parameters
    ----------
    amplitude : float
        a [m] (>= 0); the demand spans 0 .. 2a. The thesis uses 0.020 m.
    frequency : float
        f [Hz] (> 0).

    Raises
    ------
    ConfigError
        If ``amplitude`` is negative or non-finite, or ``frequency`` is not a
        finite positive number.
    """

    __slots__ = ('_a', '_f', '_w', '_aw', '_aw2', '_aw3')

    def __init__(self, amplitude: float, frequency: float) -> None:
        a = float(amplitude)
        f = float(frequency)
        if not math.isfinite(a) or a < 0.0:
            raise ConfigError(f'demand amplitude = {amplitude!r} m must be finite and >= 0')
        if not math.isfinite(f) or f <= 0.0:
            raise ConfigError(f'demand frequency = {frequency!r} Hz must be finite and > 0')
        w = 2.0 * math.pi * f
        self._a = a
        self._f = f
        self._w = w
        self._aw = a * w
        self._aw2 = a * w * w
        self._aw3 = a * w * w * w

    @classmethod
    def from_settings(cls, settings) -> SinusoidDemand:
        """Build from a :class:`ehas_plant.rig.description.DemandSettings` (amplitude, frequency)."""
        return cls(settings.amplitude, settings.frequency)

    @property
    def amplitude(self) -> float:
        """a [m]."""
        return self._a

    @property
    def frequency(self) -> float:
        """f [Hz]."""
        return self._f

    @property
    def angular_frequency(self) -> float:
        """w = 2 pi f [rad/s]."""
        return self._w

    @property
    def period(self) -> float:
        """T = 1/f [s]."""
        return 1.0 / self._f

    @property
    def peak_velocity(self) -> float:
        """max |y_d'| = a w [m/s] (spec 2.1)."""
        return self._aw

    def sample(self, t: float) -> tuple[float, float, float, float]:
        """Demand and derivatives at time ``t`` [s] (3.12a).

        Returns
        -------
        tuple of float
            (y_d [m], y_d' [m/s], y_d'' [m/s^2], y_d''' [m/s^3]).

        Raises
        ------
        SimulationError
            If ``t`` is NaN or infinite.
        """
        wt = self._w * t
        if wt - wt != 0.0:  # NaN or inf
            raise SimulationError(f'demand time t = {t!r} s is not finite')
        s = math.sin(wt)
        c = math.cos(wt)
        return (self._a * (1.0 - c), self._aw * s, self._aw2 * c, -self._aw3 * s)

    def sample_array(self, t: np.ndarray) -> np.ndarray:
        """Vectorised :meth:`sample`: an array of shape (len(t), 4), bit-identical to it.

        Each row is (y_d, y_d', y_d'', y_d'''). The rows are computed by calling
        :meth:`sample` (math.sin/cos), because numpy's vectorised sin/cos may differ
        from libm by an ulp.
        """
        tt = np.asarray(t, dtype=float).ravel()
        out = np.empty((tt.size, 4), dtype=float)
        sample = self.sample
        for i, ti in enumerate(tt.tolist()):
            out[i] = sample(ti)
        return out

    def __repr__(self) -> str:
        return f'SinusoidDemand(amplitude={self._a!r}, frequency={self._f!r})'
