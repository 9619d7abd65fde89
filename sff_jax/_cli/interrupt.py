"""Ctrl-C as the command line's own: one line, `sff-jax: interrupted`, and exit status 130, at
once, whatever the process is doing.

Letting SIGINT raise `KeyboardInterrupt` did not do that. Raised while XLA compiled, the
unwinding reached the interpreter's teardown with XLA's compile threads still running, and the
process died with a segmentation fault (139); raised inside a garbage-collector callback
(`jax`'s `_xla_gc_callback`), it was printed as "Exception ignored" and lost, and the command
ran on to its end; and a Python-level handler runs only when the main thread next executes
Python, which it does not during a compile. So `install` gives SIGINT a handler that does
nothing but let the interpreter write the signal to a wake-up pipe (`signal.set_wakeup_fd`,
written from the C-level handler as the signal arrives), and a watcher thread waiting on that
pipe ends the process: it runs the clean-ups registered with `on_interrupt` (e.g. a sweep that
has written no chunk removes the directories it created), prints the line, flushes stdout and
stderr, and calls `os._exit(130)`, with no unwinding and no teardown.

What must survive an interrupt is on disk by construction: a sweep's chunks and metadata are
written to hidden names and renamed into place, so the directory is resumable at any instant
(a partial file is removed by `--resume`).
"""

import contextlib
import os
import signal
import sys
import threading

EXIT_INTERRUPTED = 130
"""Ctrl-C (SIGINT): the shell's status for it."""

_cleanups: list = []
_lock = threading.Lock()


def _ignore(signum, frame) -> None:
    """The Python-level SIGINT handler: nothing (the watcher thread acts on the wake-up)."""


def _exit_now() -> None:
    with _lock:
        cleanups = list(reversed(_cleanups))
    for cleanup in cleanups:
        with contextlib.suppress(Exception):
            cleanup()
    with contextlib.suppress(Exception):  # on a terminal, below a bar drawn in place
        sys.stderr.write(("\n" if sys.stderr.isatty() else "") + "sff-jax: interrupted\n")
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(EXIT_INTERRUPTED)


def _watch(fd: int) -> None:
    while True:
        try:
            data = os.read(fd, 512)
        except InterruptedError:
            continue
        except OSError:
            return
        if not data:
            return
        if signal.SIGINT in data:
            _exit_now()


def install() -> bool:
    """Make Ctrl-C end this process at once with status 130 (module doc). Only from the main
    thread, and only where SIGINT still has Python's default handler (not under a test runner or
    an application that handles it); returns whether it was installed."""
    if threading.current_thread() is not threading.main_thread():
        return False
    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        return False
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)
    try:
        signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
    except ValueError:
        os.close(read_fd)
        os.close(write_fd)
        return False
    signal.signal(signal.SIGINT, _ignore)
    threading.Thread(target=_watch, args=(read_fd,), name="sff-jax-interrupt",
                     daemon=True).start()
    return True


@contextlib.contextmanager
def on_interrupt(cleanup):
    """Run `cleanup()` if Ctrl-C ends the process inside this block (from the watcher thread,
    while the main thread is stopped wherever it was: keep it to removing files this run made)."""
    with _lock:
        _cleanups.append(cleanup)
    try:
        yield
    finally:
        with _lock:
            _cleanups.remove(cleanup)
