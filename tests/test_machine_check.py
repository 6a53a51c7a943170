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
    """One second a loop: the loop ran its ~1000 periods each way, and the normal task beside a FIFO busy loop
    got less than half of its CPU (the busy loop held it; what the kernel reserves is printed, not asserted)."""
    res = machine.machine_bench(1.0, progress=False)
    assert res['fifo_allowed']
    for key in ('loop_alone', 'loop_beside_busy_own_cpu', 'loop_beside_busy_cpus'):
        r = res[key]
        assert 950 <= r['periods'] <= 1002, r
        assert r['max_late_ms'] >= 0.0
        assert len(r['late_at_s']) == min(r['late_periods'], 50), r
    assert res['loop_beside_busy_cpus']['busy_cpus'] == list(range(res['cpus']))
    fair = res['fair_server']
    assert 0.0 < fair['ran_ms'] < 0.5 * 1e3 * fair['seconds'], fair
    assert 'periods > 1 ms late' in res['text']


def test_the_sched_trace_reader_finds_a_real_time_wait_and_what_ran_meanwhile():
    """A synthetic perf script: a FIFO thread (prio 29) woken at 1.000 s on cpu0 while a normal task (prio 120)
    runs there until 1.004 s: one wait of 4 ms, with the normal task's 4 ms beside it; the shares of that second."""
    from ehas_bringup.checks import sched_trace
    lines = [
        '[000] 1.000000: sched:sched_switch: prev_comm=swapper/0 prev_pid=0 prev_prio=120 prev_state=R ==> '
        'next_comm=agent next_pid=7 next_prio=110',
        '[000] 1.000100: sched:sched_wakeup: comm=loop pid=42 prio=29 target_cpu=000',
        '[000] 1.004100: sched:sched_switch: prev_comm=agent prev_pid=7 prev_prio=110 prev_state=S ==> '
        'next_comm=loop next_pid=42 next_prio=29',
        '[000] 1.004400: sched:sched_switch: prev_comm=loop prev_pid=42 prev_prio=29 prev_state=S ==> '
        'next_comm=swapper/0 next_pid=0 next_prio=120',
        '[000] 1.900000: sched:sched_switch: prev_comm=swapper/0 prev_pid=0 prev_prio=120 prev_state=R ==> '
        'next_comm=swapper/0 next_pid=0 next_prio=120',
    ]
    events = list(sched_trace.parse_lines(lines))
    assert [e[0] for e in events] == ['switch', 'wakeup', 'switch', 'switch', 'switch']
    waits = sched_trace.rt_waits(events, 1e-3)
    assert len(waits) == 1
    w = waits[0]
    assert (w['thread'], w['prio'], w['cpu']) == ('loop', 29, 0)
    assert abs(w['wait_ms'] - 4.0) < 1e-6
    assert list(w['meanwhile_ms']) == ['agent:110'] and abs(w['meanwhile_ms']['agent:110'] - 4.0) < 1e-6
    (row,) = sched_trace.cpu_shares(events, 1.0)
    # of the first second: the agent 4.1 ms, the loop 0.3 ms, idle from 1.0044 to 1.9 s
    assert abs(row['normal'] - 0.41) < 1e-6 and abs(row['rt'] - 0.03) < 1e-6 and abs(row['idle'] - 89.56) < 1e-6
    assert set(row['top']) == set()                        # no task took 5 % of that second
