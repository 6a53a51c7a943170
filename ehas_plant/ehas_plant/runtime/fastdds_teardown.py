"""A process's DDS participant let go of its discovery listener before rmw destroys it (Fast DDS 2.14's
teardown deadlock, avoided).

The deadlock (seen about once in 300 node-process teardowns here: a hung valve_controller caught with gdb,
``docs/timing.md``, "The teardown deadlock"): ``rmw_destroy_node`` of a process's last node destroys its DDS
participant, and ``rmw_fastrtps_shared_cpp::destroy_participant`` first calls
``DomainParticipant::set_listener(nullptr)`` with no timeout. That call holds the participant's listener mutex
and waits on a condition variable until no listener callback is running, with the deadline
``steady_clock::time_point::max()``. The wheel's libstdc++ turns a steady-clock deadline into a system-clock
one (``max - steady_now + system_now``, read off its disassembly): the sum overflows to a negative time whose
nanoseconds are negative too, so ``pthread_cond_timedwait`` returns EINVAL at once *without ever releasing the
mutex*, and the loop spins. If a discovery callback was under way at that moment (at a run's end the other
nodes remove their endpoints at the same time), it needs that mutex to end, never gets it, and the process
spins on one core for good (once for 20 minutes, until the teardown backstop was added).

The avoidance: before the teardown destroys any node, :func:`release_listener` calls the same
``set_listener(nullptr, timeout)`` itself with a finite timeout. Its deadline is then a valid time, the wait
releases the mutex, a running callback ends, and the listener is detached; the later call in rmw finds no
callback able to start and returns at once. Nothing of the node's is lost: after a run the participant's
listener only kept rmw's graph cache of *other* participants up to date, and the node's own removal is still
announced (rmw publishes it on ``ros_discovery_info``, DDS disposes its endpoints and the participant).

It reaches Fast DDS through ctypes: ``rcl_node_get_rmw_handle`` (rcl's C API),
``rmw_fastrtps_cpp::get_domain_participant`` (rmw_fastrtps_cpp's public C++ API) and
``eprosima::fastdds::dds::DomainParticipant::set_listener(DomainParticipantListener*, std::chrono::seconds)``,
each looked up in the library the process has already loaded. Under another rmw, or when a symbol is missing,
it does nothing and says why; ``tests/test_fastdds_teardown.py`` calls it on a real node, so a change of any of
them fails the suite instead of bringing the deadlock back unnoticed.
"""
from __future__ import annotations

import ctypes
from typing import Any

__all__ = ['RELEASE_TIMEOUT', 'RELEASE_TRIES', 'release_listener', 'fastdds_symbols']

#: [s] each wait for a running discovery callback to end (a callback takes microseconds)
RELEASE_TIMEOUT = 1
#: waits before giving up (the teardown then goes on as before, under its backstop)
RELEASE_TRIES = 3

_SET_LISTENER = ('_ZN8eprosima7fastdds3dds17DomainParticipant12set_listenerEPNS1_25DomainParticipantListenerE'
                 'NSt6chrono8durationIlSt5ratioILl1ELl1EEEE')
_GET_PARTICIPANT = '_ZN16rmw_fastrtps_cpp22get_domain_participantEP10rmw_node_s'
_RETCODE_OK = 0

_symbols: Any = None


def _loaded(stem: str) -> str | None:
    """The path of the loaded shared library whose file name starts with ``stem`` (``/proc/self/maps``)."""
    try:
        with open('/proc/self/maps') as f:
            for line in f:
                path = line.rstrip('\n').split(None, 5)[-1]
                if path.startswith('/') and path.rsplit('/', 1)[-1].startswith(stem):
                    return path
    except OSError:
        pass
    return None


def fastdds_symbols() -> tuple[Any, Any, Any] | str:
    """(rcl_node_get_rmw_handle, get_domain_participant, set_listener) as ctypes functions, or the reason
    they cannot be had (a sentence)."""
    global _symbols
    if _symbols is not None:
        return _symbols
    found = {}
    for stem in ('librcl.so', 'librmw_fastrtps_cpp.so', 'libfastrtps.so'):
        path = _loaded(stem)
        if path is None:
            _symbols = f'{stem} is not loaded in this process'
            return _symbols
        found[stem] = ctypes.CDLL(path)
    try:
        rmw_handle = found['librcl.so'].rcl_node_get_rmw_handle
        participant = getattr(found['librmw_fastrtps_cpp.so'], _GET_PARTICIPANT)
        set_listener = getattr(found['libfastrtps.so'], _SET_LISTENER)
    except AttributeError as exc:
        _symbols = f'a symbol is missing: {exc}'
        return _symbols
    rmw_handle.restype, rmw_handle.argtypes = ctypes.c_void_p, [ctypes.c_void_p]
    participant.restype, participant.argtypes = ctypes.c_void_p, [ctypes.c_void_p]
    # ReturnCode_t (one uint32) comes back in eax; std::chrono::seconds (one int64) goes in a register
    set_listener.restype, set_listener.argtypes = ctypes.c_uint32, [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int64]
    _symbols = (rmw_handle, participant, set_listener)
    return _symbols


def release_listener(node: Any) -> str | None:
    """Detach the discovery listener of ``node``'s DDS participant (shared by every node of the process),
    waiting for a running callback to end. None when done, or when there is nothing to do (another rmw than
    rmw_fastrtps_cpp: the deadlock is Fast DDS's); otherwise why not (a sentence: a missing symbol, a gone node,
    a callback that did not end in RELEASE_TRIES x RELEASE_TIMEOUT). Never raises."""
    try:
        import rclpy
        rmw = rclpy.get_rmw_implementation_identifier()
        if rmw != 'rmw_fastrtps_cpp':
            return None
        syms = fastdds_symbols()
        if isinstance(syms, str):
            return syms
        rmw_handle, participant_of, set_listener = syms
        with node.handle:
            rmw_node = rmw_handle(node.handle.pointer)
        participant = participant_of(rmw_node) if rmw_node else None
        if not participant:
            return 'the node has no DDS participant'
        for _ in range(RELEASE_TRIES):
            if set_listener(participant, None, RELEASE_TIMEOUT) == _RETCODE_OK:
                return None
        return f'a discovery callback was still running after {RELEASE_TRIES} x {RELEASE_TIMEOUT} s'
    except Exception as exc:  # noqa: BLE001 - a teardown aid must never break the teardown
        return f'{type(exc).__name__}: {exc}'
