"""How every executable of the project stops on SIGINT or SIGTERM (no rclpy: the bag writer and
plain scripts use it too).

A process started in the background by a script (``cmd &`` in a non-interactive shell,
``nohup``, many CI runners) inherits SIGINT ignored, and Python then installs no
KeyboardInterrupt handler: Ctrl-C and ``kill -INT`` would do nothing. So each executable calls
``stop_on_signals()`` at start, as rclpy installs its own handler whatever it inherits, and
before it imports its modules (platform_sim.executables).

The first SIGINT or SIGTERM raises KeyboardInterrupt: the executable closes what it has open
(a bag, its nodes) and exits. Later ones are ignored, so that a second signal (``ros2 launch``
forwards Ctrl-C after the terminal has sent it, then escalates to SIGTERM) cannot cut that
closing short and print a traceback; SIGKILL still ends a process that hangs. A signal during
a ``closing()`` section (a bag being completed, nodes being destroyed) waits for its end. Once
the executable returns, both signals are ignored: while the interpreter shuts down it puts
back the default action of every signal it handled, and a late signal would then kill the
process (exit -2 instead of 0).
"""
import atexit
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class _StopState:
    requested = False  # a stop signal has arrived
    pending = False  # ... during a closing section, which raises it at its end
    closing_depth = 0


_state = _StopState()


def _on_stop_signal(signum, frame) -> None:
    if _state.requested:
        return
    _state.requested = True
    if _state.closing_depth:
        _state.pending = True
        return
    raise KeyboardInterrupt


def stop_on_signals() -> None:
    """SIGINT and SIGTERM stop this process cleanly, whatever disposition it inherited."""
    for signum in STOP_SIGNALS:
        signal.signal(signum, _on_stop_signal)
    atexit.register(_ignore_stop_signals)


def _ignore_stop_signals() -> None:
    for signum in STOP_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)


def stop_requested() -> bool:
    """Whether a stop signal has arrived (then the process is on its way out)."""
    return _state.requested


@contextmanager
def closing() -> Iterator[None]:
    """A section that a stop signal must not cut short: a signal during it raises
    KeyboardInterrupt when it ends. Only the main thread receives signals; elsewhere this
    does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _state.closing_depth += 1
    try:
        yield
    finally:
        _state.closing_depth -= 1
        if not _state.closing_depth and _state.pending:
            _state.pending = False
            raise KeyboardInterrupt
