"""``./ehas bench --message-costs`` runs end to end and reports every figure (no timing is asserted)."""
from __future__ import annotations

import os

import pytest

pytestmark = pytest.mark.skipif(not os.environ.get('AMENT_PREFIX_PATH'), reason='needs the ./ehas environment')


def test_message_costs_reports_every_figure(monkeypatch):
    from run_processes import fresh_domain
    from ehas_bringup.checks.message_costs import message_costs
    monkeypatch.setenv('ROS_DOMAIN_ID', str(fresh_domain()))
    before = dict(os.environ)
    lines: list[str] = []
    res = message_costs(lines, count=60)
    for key in ('local_1_taken', 'local_12_taken', 'local_12_never_taken', 'remote_1', 'remote_1_local_1_taken'):
        assert res[key].get('publish_us', 0) > 0, (key, res[key])
    assert res['mcap_write']['fast_add_message_us'] > 0 and res['controllers_12']['shared_codec_per_tick_us'] > 0
    assert 'FastWriter' in '\n'.join(lines) and dict(os.environ) == before
