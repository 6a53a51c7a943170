"""Tests of the sinusoidal demand (3.12a) in ehas_kinematics.plans.demand."""
import math

import numpy as np
import pytest

from ehas_kinematics.plans.demand import SinusoidDemand
from ehas_plant.errors import ConfigError, SimulationError
from ehas_plant.rig.description import DemandSettings, load_rig


@pytest.mark.parametrize('freq', [0.1, 1.0, 4.0])
def test_derivatives_match_finite_differences(freq):
    """y', y'', y''' agree with central differences of y, y', y''."""
    d = SinusoidDemand(0.02, freq)
    h = 1e-6 / freq
    for t in np.linspace(0.0, 2.0 / freq, 37):
        lo, mid, hi = d.sample(t - h), d.sample(t), d.sample(t + h)
        for i in range(3):
            fd = (hi[i] - lo[i]) / (2.0 * h)
            scale = 0.02 * (2.0 * math.pi * freq) ** (i + 1)
            assert abs(fd - mid[i + 1]) < 1e-6 * scale, (t, i, fd, mid[i + 1])


def test_starts_at_rest_and_spans_zero_to_two_a():
    """The demand starts at rest at 0, reaches 2a at T/2 and returns to 0 at T."""
    a, f = 0.02, 1.5
    d = SinusoidDemand(a, f)
    w = 2 * math.pi * f
    y, y1, y2, y3 = d.sample(0.0)
    assert (y, y1, y3) == (0.0, 0.0, 0.0)
    assert y2 == pytest.approx(a * w * w, rel=1e-15)
    assert d.sample(0.5 / f)[0] == pytest.approx(2 * a, rel=1e-15)
    assert d.sample(0.25 / f)[1] == pytest.approx(a * w, rel=1e-15)
    assert d.peak_velocity == pytest.approx(a * w, rel=1e-15)
    assert abs(d.sample(1.0 / f)[0]) < 1e-15


def test_matches_printed_thesis_form():
    """y_d equals a sin(2 pi f t + 3 pi/2) + a as printed in (3.12a)."""
    a, f = 0.02, 0.7
    d = SinusoidDemand(a, f)
    for t in np.linspace(0, 3, 101):
        assert d.sample(t)[0] == pytest.approx(a * math.sin(2 * math.pi * f * t + 1.5 * math.pi) + a, abs=1e-15)


def test_sample_array_is_bit_identical_to_sample():
    """sample_array rows equal sample() exactly (not just to rounding)."""
    d = SinusoidDemand(0.02, 3.3)
    rng = np.random.default_rng(1)
    t = np.concatenate([np.arange(0, 2.0, 1e-3), rng.uniform(0, 1e4, 500)])
    arr = d.sample_array(t)
    assert arr.shape == (t.size, 4) and arr.dtype == np.float64
    ref = np.array([d.sample(float(ti)) for ti in t])
    assert np.array_equal(arr, ref)
    assert arr.tobytes() == ref.tobytes()
    assert np.array_equal(d.sample_array([0.0, 0.25]), np.array([d.sample(0.0), d.sample(0.25)]))


def test_from_settings_uses_amplitude_and_frequency():
    """from_settings takes a and f from DemandSettings (the rig file's demand)."""
    rig = load_rig('single_cylinder')
    d = SinusoidDemand.from_settings(rig.demand)
    assert (d.amplitude, d.frequency) == (rig.demand.amplitude, rig.demand.frequency)
    d2 = SinusoidDemand.from_settings(DemandSettings(amplitude=0.01, frequency=2.0, cycles=1.0))
    assert d2.sample(0.125) == SinusoidDemand(0.01, 2.0).sample(0.125)
    assert d2.period == 0.5


@pytest.mark.parametrize('a,f', [(-0.01, 1.0), (float('nan'), 1.0), (0.02, 0.0), (0.02, -1.0),
                                 (0.02, float('inf')), (float('inf'), 1.0)])
def test_invalid_parameters_rejected(a, f):
    """Negative/non-finite amplitude and non-positive/non-finite frequency raise ConfigError."""
    with pytest.raises(ConfigError):
        SinusoidDemand(a, f)


@pytest.mark.parametrize('t', [float('nan'), float('inf'), -float('inf')])
def test_nonfinite_time_raises(t):
    """A NaN/inf sample time raises SimulationError instead of returning NaN."""
    with pytest.raises(SimulationError):
        SinusoidDemand(0.02, 1.0).sample(t)
