"""A rig process keeps transparent huge pages out (``process.disable_transparent_hugepages``): the kernel's
``khugepaged`` collapsing numpy's advised arrays held the memory-map lock while the 1 kHz loop page-faulted."""
import subprocess
import sys

import pytest

PROBE = '''
import ctypes
from ehas_plant.runtime.process import disable_transparent_hugepages
libc = ctypes.CDLL(None, use_errno=True)
libc.prctl(41, 0, 0, 0, 0)                   # PR_SET_THP_DISABLE 0: as a process that did not inherit it
before = libc.prctl(42, 0, 0, 0, 0)          # PR_GET_THP_DISABLE
done = disable_transparent_hugepages()
after = libc.prctl(42, 0, 0, 0, 0)
print(before, done, after)
'''


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='prctl(PR_SET_THP_DISABLE) is Linux only')
def test_a_rig_process_turns_transparent_huge_pages_off():
    out = subprocess.run([sys.executable, '-c', PROBE], capture_output=True, text=True, check=True).stdout.split()
    assert out == ['0', 'True', '1'], out
