"""`./ehas bench --machine` (ehas_bringup.checks.machine): the scheduler's effect on a 1 kHz SCHED_FIFO loop."""
import os

import pytest
from ehas_bringup.checks import machine


def test_steal_time_is_read_from_proc_stat():
    s = machine.steal_ms()
    if not os.path.exists('/proc/stat'):
        assert s is None
    else:
        assert s is not None and s >= 0.0


@pytest.mark.skipif(not machine._fifo_allowed(), reason='SCHED_FIFO not allowed here (not root)')
def test_a_short_machine_bench_measures_every_part():
    """One second a loop: the loop ran its ~1000 periods both ways, and the normal task beside a FIFO busy loop
    got less than half of its CPU (the busy loop held it; what the kernel reserves is printed, not asserted)."""
    res = machine.machine_bench(1.0, progress=False)
    assert res['fifo_allowed']
    for key in ('loop_alone', 'loop_beside_busy_cpus'):
        r = res[key]
        assert 950 <= r['periods'] <= 1002, r
        assert r['max_late_ms'] >= 0.0 and r['late_periods'] == len(r['late_at_s']) or r['late_periods'] > 50
    assert res['loop_beside_busy_cpus']['busy_cpus'] == list(range(res['cpus']))
    fair = res['fair_server']
    assert 0.0 < fair['ran_ms'] < 0.5 * 1e3 * fair['seconds'], fair
    assert 'periods > 1 ms late' in res['text']
