"""The plan's tick of a sample stamp (``SampleTicks``): lockstep stamps are t_k, realtime stamps wall-clock
times counted from the first one a reader sees (the rig's first measurement, the motion planner's t = 0)."""
import pytest

from ehas_plant.runtime.node_common import SampleTicks

TICK_NS = 1_000_000


def test_lockstep_stamps_are_the_ticks_themselves():
    ticks = SampleTicks('lockstep', TICK_NS)
    assert [ticks.of(k * TICK_NS) for k in (5, 0, 7, 12_000)] == [5, 0, 7, 12_000]


@pytest.mark.parametrize('jitter_ns', [0, 180_000, -180_000, 450_000])
def test_realtime_counts_ticks_from_the_first_stamp_to_the_nearest_tick(jitter_ns):
    start = 1_766_620_000_123_456_789     # a wall-clock stamp [ns]
    ticks = SampleTicks('realtime', TICK_NS)
    assert ticks.of(start) == 0
    for k in (1, 2, 999, 25_000):
        assert ticks.of(start + k * TICK_NS + jitter_ns) == k
    assert ticks.of(start - 3 * TICK_NS) == 0     # an older sample than the first: tick 0, never negative
