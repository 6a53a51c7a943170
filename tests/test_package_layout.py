"""The layout's promises that an import can break: core modules never import rclpy; light shells load no numba.

Each module is imported alone in a fresh interpreter (what a node process does at its start).
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: the core: physics, rig description, instruments, control laws, identification, stability, monitoring,
#: kinematics and plans, the offline simulator (architecture: "Core and shell")
CORE_PACKAGES = ('ehas_plant.physics', 'ehas_plant.rig', 'ehas_plant.io', 'ehas_control.laws',
                 'ehas_control.stability', 'ehas_control.monitoring', 'ehas_control.identification',
                 'ehas_kinematics.plans', 'ehas_bringup.offline')
CORE_MODULES = ('ehas_kinematics.leg', 'ehas_kinematics.leg_kernel', 'ehas_kinematics.quadruped',
                'ehas_kinematics.quadruped_task', 'ehas_plant.errors')
#: processes whose start must not wait for numba's import and cache (the first tick waits for every node)
NO_NUMBA = ('ehas_bringup.recording.recorder_node', 'ehas_plant.io_node', 'ehas_kinematics.planner_node',
            'ehas_kinematics.fk_node', 'ehas_bringup.rig_container', 'ehas_plant.rig.description')


def _modules_of(package: str) -> list[str]:
    top = package.split('.')[0]
    folder = ROOT / top / package.replace('.', '/')
    return sorted(package + '.' + '.'.join(p.relative_to(folder).with_suffix('').parts)
                  for p in folder.rglob('*.py') if p.name != '__init__.py')


def _loaded_after_import(module: str) -> set[str]:
    code = f'import sys, json, {module}; print(json.dumps(sorted(sys.modules)))'
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


def _core_modules() -> list[str]:
    return [m for p in CORE_PACKAGES for m in _modules_of(p)] + list(CORE_MODULES)


def test_the_core_packages_hold_modules():
    assert all(_modules_of(p) for p in CORE_PACKAGES)


@pytest.mark.parametrize('module', _core_modules())
def test_a_core_module_never_imports_rclpy(module):
    loaded = _loaded_after_import(module)
    assert 'rclpy' not in loaded, f'{module} imports rclpy'


@pytest.mark.parametrize('module', NO_NUMBA)
def test_a_light_process_does_not_load_numba(module):
    loaded = _loaded_after_import(module)
    assert 'numba' not in loaded, (f'{module} loads numba (via '
                                   f'{sorted(m for m in loaded if m.startswith("ehas_") and "physics" in m)})')
