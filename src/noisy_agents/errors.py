"""The one exception type that the command line turns into an ``error:`` line and exit status 2,
and the stop that SIGTERM raises."""

import contextlib
import signal
import threading
from collections.abc import Iterator


class UserError(Exception):
    """A mistake in what the user asked for (bad name, bad value, missing file).

    The message is one line that says what is wrong and what to do about it.
    """


class Terminated(KeyboardInterrupt):
    """SIGTERM (``kill``, a scheduler's time limit), raised as Ctrl-C is, so that every command
    stops the same way: checkpoints kept, one line printed."""


#: Set once SIGTERM arrived: libraries that catch the raised stop (Ray's ``ray.wait``) may
#: turn it into a plain KeyboardInterrupt.
sigterm_received = threading.Event()


def _terminate(signum: int, frame: object) -> None:
    sigterm_received.set()
    raise Terminated


def stop_on_sigterm() -> None:
    """Make SIGTERM raise :class:`Terminated` in the main thread. Call it again after a library
    installs its own handler (Ray's, which dumps a C++ stack trace and exits)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)


@contextlib.contextmanager
def stops_deferred() -> Iterator[None]:
    """Hold Ctrl-C and SIGTERM until the block ends (a checkpoint being written), then deliver
    them: a stop raised inside a library's code can come out as another error (torch.save's
    RuntimeError), and the write is short. Python runs signal handlers in the main thread only,
    so elsewhere the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    stops = (signal.SIGINT, signal.SIGTERM)
    held: list[int] = []
    handlers = {stop: signal.signal(stop, lambda signum, _: held.append(signum)) for stop in stops}
    try:
        yield
    finally:
        for stop, handler in handlers.items():
            signal.signal(stop, handler)
        if held:
            signal.raise_signal(held[0])
