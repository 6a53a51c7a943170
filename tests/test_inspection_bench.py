"""``./ehas bench --inspection --arrangement A`` runs the rig in A (it once ran the rig's default whatever was
asked): the arrangement and transport reach ``run_graph`` (a stand-in here; the runs need ``ros2``)."""
from pathlib import Path
from types import SimpleNamespace

import ehas_bringup.bringup as bringup
from ehas_bringup.checks import inspection
from ehas_plant.rig.description import load_rig


def test_the_inspection_run_is_started_in_the_asked_arrangement(tmp_path, monkeypatch):
    asked = {}

    def fake_run_graph(rig, **kwargs):
        asked.update(kwargs)
        return SimpleNamespace(run_dir=tmp_path, problems=[], mcap=Path(tmp_path / 'none.mcap'))
    monkeypatch.setattr(bringup, 'run_graph', fake_run_graph)
    out = inspection._one_run(load_rig('single_cylinder'), 0.5, tmp_path, False, None, 'udp', 'composed-all')
    assert asked['arrangement'] == 'composed-all' and asked['transport'] == 'udp' and asked['mode'] == 'realtime'
    assert out['tools'] is False and out['problems'] == []
