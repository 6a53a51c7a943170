"""The container's slow-period trace (``EHAS_SLOW_PERIOD_MS``, :class:`ehas_plant.runtime.spin.SlowPeriods`): a
period over the threshold is logged with the nodes that took it; one under it is not; a long garbage
collection is logged; the trace unhooks itself from the collector when read."""
import gc
import time
from types import SimpleNamespace

from ehas_plant.runtime.spin import Host, SlowPeriods


def _host(names):
    """The counters of a :class:`Host` (and its per-node sum, Host's own) without a ROS node behind them."""
    nodes = [SimpleNamespace(get_name=lambda n=n: n) for n in names]
    host = SimpleNamespace(nodes=nodes, step_ns=[0] * len(names),
                           spinner=SimpleNamespace(busy_ns=[0] * len(names), service_ns=0))
    host.node_ns = lambda: Host.node_ns(host)
    return host


def test_a_slow_period_names_the_nodes_that_took_it():
    host = _host(['plant', 'io_module', 'recorder'])
    trace = SlowPeriods(1.0)
    try:
        woke = time.perf_counter_ns()
        before = trace.begin(host)
        host.step_ns[0] += 3_000_000          # the plant's step: 3 ms
        host.spinner.busy_ns[2] += 500_000    # the recorder's callbacks: 0.5 ms
        host.spinner.service_ns += 200_000
        while time.perf_counter_ns() - woke < 1_200_000:
            pass
        trace.end(host, woke, before)
        woke = time.perf_counter_ns()
        trace.end(host, woke, trace.begin(host))   # a quick period: not logged
        n = 20000
        junk = [[i] for i in range(n)]             # enough young objects for a collection to take a while
        t0 = time.perf_counter_ns()
        gc.collect()
        slow_gc = time.perf_counter_ns() - t0 > 200_000
        del junk
    finally:
        lines = trace.lines(0)
    assert not any(getattr(c, '__self__', None) is trace for c in gc.callbacks)
    periods = [ln for ln in lines if ln.startswith('slow period')]
    assert len(periods) == 1
    assert 'plant 3.00' in periods[0] and 'recorder 0.50' in periods[0] and 'services 0.20' in periods[0]
    assert periods[0].index('plant') < periods[0].index('recorder')
    if slow_gc:
        assert any(ln.startswith('garbage collection (generation 2)') for ln in lines)
