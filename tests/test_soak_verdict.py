"""The soak's verdict (issue 12): every node's memory growth within ``growth_limit_mb``; the recorder's within
that plus its MCAP index per MB recorded (the summary grows with the file by design); a stuck minute fails."""
from __future__ import annotations

from ehas_bringup.checks.soak import RECORDER_INDEX_KB_PER_MB, SoakReport, judge, memory_bounds


def _report(growth: dict[str, float], recorded_mb: float, per_minute=None) -> SoakReport:
    rep = SoakReport(30)
    base = {n: 100.0 for n in growth}
    rep.samples = [{'t_s': 5.0, 'rss_mb': {n: 90.0 for n in growth}, 'mcap_mb': 1.0},
                   {'t_s': 60.0, 'rss_mb': base, 'mcap_mb': 80.0},
                   {'t_s': 1800.0, 'rss_mb': {n: 100.0 + g for n, g in growth.items()}, 'mcap_mb': 80.0 + recorded_mb}]
    rep.per_minute = per_minute or [{'minute': 1, 'samples': 60000}]
    judge(rep, 60.0, 20.0)
    return rep


def test_the_recorders_bound_grows_with_the_recording():
    b = memory_bounds(20.0, 2420.0)
    assert b['any'] == 20.0 and b['recorder'] == 20.0 + RECORDER_INDEX_KB_PER_MB * 2.42


def test_the_measured_soak_passes_and_a_leak_fails():
    # the 30-minute soak of 2026-12-23: recorder +35 MB for 2.42 GB recorded, the rig nodes flat
    ok = _report({'recorder': 35.0, 'io_module': 1.2, 'plant': 0.4}, 2420.0)
    assert ok.verdict == 'ok', ok.verdict
    assert ok.growth_mb['recorder'] == 35.0 and ok.bounds_mb['recorder'] > 35.0
    leak = _report({'recorder': 35.0, 'io_module': 1.2}, 100.0)          # the same growth for 100 MB: a leak
    assert 'recorder 35 > 21.6 MB' in leak.verdict
    node = _report({'recorder': 5.0, 'io_module': 25.0}, 2420.0)
    assert 'io_module 25 > 20 MB' in node.verdict


def test_a_container_hosting_the_recorder_gets_its_bound_and_a_stuck_minute_fails():
    rep = _report({'rig_container': 35.0}, 2420.0)
    assert rep.verdict == 'ok' and rep.bounds_mb['rig_container'] > 20.0
    apart = _report({'recorder': 5.0, 'rig_container': 35.0}, 2420.0)   # composed: the container has no index
    assert 'rig_container 35 > 20 MB' in apart.verdict
    stuck = _report({'recorder': 1.0}, 10.0, per_minute=[{'minute': 1, 'samples': 60000}, {'minute': 2, 'samples': 0}])
    assert 'minutes without a sample: [2]' in stuck.verdict
