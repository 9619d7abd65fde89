"""Progress on stderr for long runs (tqdm): a sweep's bar of scenarios, and the phases of one
long solve.

Where the bar goes decides how it is drawn:
- a terminal: redrawn in place, ~10 times a second at most;
- a notebook with ipywidgets: tqdm's widget; without ipywidgets, the text bar, which Jupyter
  redraws in place;
- anything else (a log file, a pipe, SLURM's output, CI): one line per update, at most one every
  `LOG_INTERVAL_S` seconds, plus the final one, so that a log reads as lines rather than as one
  line of carriage returns.

A solve is one compiled program, so what it can show without a host callback inside that program
(which would also keep the program out of the persistent compilation cache) is its phase —
compiling, then solving (the truth-plant re-simulation included) — with the time spent so far.
"""

import os
import sys
import threading
import time

from tqdm import tqdm

LOG_INTERVAL_S = 30.0
"""Least seconds between two progress lines in a log (stderr not a terminal)."""


class _Lines:
    """A stream adapter for logs: each tqdm redraw becomes a line of its own."""

    def __init__(self, stream):
        self.stream, self._last = stream, None

    def write(self, text: str) -> None:
        text = text.replace("\r", "").strip()
        if text and text != self._last:  # tqdm's close redraws the last state once more
            self.stream.write(text + "\n")
            self._last = text

    def flush(self) -> None:
        self.stream.flush()


def _is_tty(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


def _columns(stream) -> int:
    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, ValueError, OSError):
        return 0


def _notebook_widgets() -> bool:
    """True in a Jupyter kernel that can show ipywidgets."""
    shell = getattr(sys.modules.get("IPython"), "get_ipython", lambda: None)()
    if type(shell).__name__ != "ZMQInteractiveShell":
        return False
    try:
        import ipywidgets  # noqa: F401
    except ImportError:
        return False
    return True


def progress_bar(total: int | None, *, initial: int = 0, unit: str = "scenarios",
                 desc: str | None = None, stream=None, enabled: bool = True,
                 bar_format: str | None = None) -> tqdm:
    """A tqdm bar of `total` items (`unit`), `initial` of them already done, on `stream`
    (default stderr), drawn for where it goes (module doc); `enabled=False`: a silent one."""
    stream = sys.stderr if stream is None else stream
    options = dict(total=total, initial=initial, unit=f" {unit}", desc=desc, disable=not enabled,
                   bar_format=bar_format)
    if enabled and stream is sys.stderr and _notebook_widgets():
        from tqdm.notebook import tqdm as notebook_tqdm

        return notebook_tqdm(**options)
    if _is_tty(stream):
        sized = _columns(stream) > 0  # a terminal that reports no size (some ptys): 80 x 20
        return tqdm(file=stream, dynamic_ncols=sized, ncols=None if sized else 80,
                    nrows=None if sized else 20, **options)
    return tqdm(file=_Lines(stream), mininterval=LOG_INTERVAL_S, ncols=80, ascii=True, **options)


class SolvePhases:
    """The phases of one long solve on stderr: `label: phase  [elapsed]`, ticking once a second
    on a terminal, a line per phase in a log; `close()` ends it with the total time."""

    def __init__(self, label: str, *, stream=None, enabled: bool = True):
        self.label, self.t0 = label, time.perf_counter()
        stream = sys.stderr if stream is None else stream
        self._bar = progress_bar(None, desc=f"{label}: starting", stream=stream, enabled=enabled,
                                 bar_format="{desc}  [{elapsed}]")
        self._tick = None
        if enabled and _is_tty(stream):  # in place: tick once a second; in a log, no ticks
            self._stop = threading.Event()
            self._tick = threading.Thread(target=self._refresh, daemon=True)
            self._tick.start()

    def _refresh(self) -> None:
        while not self._stop.wait(1.0):
            self._bar.refresh()

    def phase(self, name: str) -> None:
        """Start phase `name` (e.g. "compiling", "solving")."""
        self._bar.set_description_str(f"{self.label}: {name}", refresh=True)

    def close(self, outcome: str = "done") -> None:
        if self._tick is not None:
            self._stop.set()
            self._tick.join()
        self.phase(f"{outcome} in {time.perf_counter() - self.t0:.1f} s")
        self._bar.close()

    def __enter__(self):
        return self

    def __exit__(self, kind, *_):
        self.close("done" if kind is None else "stopped")
