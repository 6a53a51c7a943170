"""The process-wide stop of a node process: the stop flag the loops poll (:func:`running`), the signals and the
parent's death that set it, and the cheap context check behind it and behind :func:`safe_publish`."""
from __future__ import annotations

import sys
from typing import Any

import rclpy

__all__ = ['safe_publish', 'running', 'request_stop', 'stop_reason']


#: [the default context watched, whether its shutdown was seen] (:func:`context_ok`)
_WATCHED: list[Any] = [None, True]


def _seen_shutdown() -> None:
    _WATCHED[1] = True


def context_ok() -> bool:
    """``rclpy.ok()`` of the default context without its cost on every call (4.0 us measured here: a lock and
    the handle's context manager; a loop and each publish asked it ~20 times a 1 ms tick). Once it answered
    True, the context's own shutdown callback says when it is no longer; before that, and after it, this is
    ``rclpy.ok()`` itself."""
    ctx = rclpy.get_default_context()
    w = _WATCHED
    if w[0] is not ctx:
        w[0], w[1] = ctx, True
    if w[1]:
        ok = rclpy.ok()
        if ok:                       # (re-)initialised: watch its next shutdown (its callbacks run once)
            ctx.on_shutdown(_seen_shutdown)
            w[1] = False
        return ok
    return True


def safe_publish(pub: Any, msg: Any) -> bool:
    """Publish unless the context is already shutting down (no 'publisher's context is invalid')."""
    try:
        if not context_ok():
            return False
        pub.publish(msg)
        return True
    except Exception as exc:  # rclpy raises RCLError / InvalidHandle while shutting down
        if rclpy.ok():
            raise
        del exc
        return False


# --- stopping -------------------------------------------------------------------------------------
# A signal only sets this flag; the loops poll :func:`running`. Raising from the signal handler (as this
# module did before) lands the exception wherever the main thread happens to be executing Python code,
# and that includes the message conversion inside rclpy's ``take_message``: the C++ side then reports
# "Unable to convert call argument '0' to Python object" (a RuntimeError), which killed the io_module at
# the end of realtime runs (issue 11). Every wait in the loops is bounded (<= 0.5 s), so the flag is seen.
_STOP: list[str] = []
STOP_SIGNALS = ('SIGINT', 'SIGTERM', 'SIGHUP')


def request_stop(reason: str) -> None:
    """Ask every loop of this process to end at its next check (signal handlers, watchdogs)."""
    if not _STOP:
        _STOP.append(reason)


def stop_reason() -> str | None:
    """Why the process is stopping (a signal's name, or a reason given to :func:`request_stop`), else None."""
    return _STOP[0] if _STOP else None


_POLLING: list[bool] = []   # set by the first running(): from then on a loop polls the stop flag


def running() -> bool:
    """True while the context is valid and no stop was requested: the condition of every node loop."""
    if not _POLLING:
        _POLLING.append(True)
    return not _STOP and context_ok()


def _install_stop_handlers() -> None:
    """SIGINT/SIGTERM/SIGHUP set the stop flag; the parent's death sends SIGTERM (Linux PR_SET_PDEATHSIG).

    With ``ros2 run`` between the bringup and the node, the bringup's own death signal reaches the
    ``ros2 run`` wrapper, and the wrapper's death now reaches the node, so no node outlives its bringup.
    """
    import os
    import signal

    def _handler(signum: int, _frame: object) -> None:
        request_stop(signal.Signals(signum).name)
        if not _POLLING:
            # still constructing (imports, parameters, a numba compile that takes a minute on a loaded
            # machine): no loop would see the flag for a while, and no message is being taken yet, so
            # end right here (run_node: exit 0). A stopped bringup then leaves no node starting up.
            raise KeyboardInterrupt

    for name in STOP_SIGNALS:
        signal.signal(getattr(signal, name), _handler)
    if sys.platform.startswith('linux'):
        try:
            import ctypes
            libc = ctypes.CDLL(None, use_errno=True)
            pr_set_pdeathsig = 1
            parent = os.getppid()
            libc.prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0)
            if os.getppid() != parent:     # the parent died before the request took effect
                request_stop('parent exited')
            elif _bringup_gone():          # under ros2 run: the bringup died before the wrapper's child got here
                request_stop('bringup exited')
        except (OSError, AttributeError):  # pragma: no cover - no prctl
            pass


def _bringup_gone() -> bool:
    """True when the bringup that started this node (``EHAS_BRINGUP`` = 'pid:start time', set by
    ehas_bringup.bringup) is no longer running. Closes the window PR_SET_PDEATHSIG leaves under ``ros2 run``:
    a bringup killed while the node was still importing takes its wrapper (whose death signal is the
    bringup's) but not the node, which had not asked for its own yet."""
    import os
    from pathlib import Path
    tag = os.environ.get('EHAS_BRINGUP', '')
    pid, _, start = tag.partition(':')
    if not pid.isdigit():
        return False
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return True
    return fields[0] in ('Z', 'X') or bool(start and fields[19] != start)
