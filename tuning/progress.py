"""A progress display for long commands that says what it is doing from the first second.

``Progress(total, desc)`` shows one status line, ``DESC: STAGE [i/N, r it/s] (t s) POSTFIX``:
the stage ("preparing", "compiling the forward gradient", "timing", "iterating"), the
iteration count and rate once iterating, and the elapsed time. A background thread refreshes
it while nothing else happens (during a compilation no callback runs). The first line
appears at the first stage change or refresh, so a command that fails at once prints only
its error.

- on a terminal the line is rewritten in place every ``TTY_INTERVAL_S`` seconds;
- otherwise (a log file, a pipe, CI) a new line is printed at every stage change, at the
  first iteration, and ``LOG_INTERVAL_S`` seconds after the last line; a "quiet" stage (the
  checks before the work, which usually end at once, or in a one-line error) is printed
  only once it has lasted ``QUIET_AFTER_S`` seconds (a cold start's check of the start
  compiles for seconds), and a terminal line is cleared when the command fails, so an
  error that comes at once stays the only line.
"""

from __future__ import annotations

import sys
import threading
import time

__all__ = ["Progress", "TTY_INTERVAL_S", "LOG_INTERVAL_S", "QUIET_AFTER_S"]

TTY_INTERVAL_S = 0.5
LOG_INTERVAL_S = 5.0
QUIET_AFTER_S = 1.0
_TICK_S = 0.1  # how often the refresh thread looks at the clock (at most)


class Progress:
    """Status line of a staged, iterating command (module docstring).

    Parameters
    ----------
    total : number of iterations of the "iterating" stage.
    desc : prefix of every line, e.g. "tune ladrc".
    stream : text stream (default ``sys.stderr``).
    tty : rewrite in place (True) or print lines (False); default ``stream.isatty()``.
    interval : seconds between refreshes; default by ``tty``.
    t0 : ``time.perf_counter()`` value the elapsed time counts from (default: now).
    quiet_after : seconds after which a quiet stage is printed off a terminal too.
    """

    def __init__(
        self,
        total: int,
        desc: str,
        stream=None,
        tty: bool | None = None,
        interval: float | None = None,
        t0: float | None = None,
        quiet_after: float = QUIET_AFTER_S,
    ):
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)()) if tty is None else tty
        self.interval = (
            (TTY_INTERVAL_S if self.tty else LOG_INTERVAL_S)
            if interval is None
            else float(interval)
        )
        if not self.interval > 0:
            raise ValueError(f"interval={interval} is out of range; allowed (0, inf)")
        self.total, self.desc = int(total), desc
        self.t0 = time.perf_counter() if t0 is None else float(t0)
        self.quiet_after = float(quiet_after)
        self.stage_name, self.n, self.postfix = "preparing", 0, ""
        self._t_stage = self._t_emit = time.perf_counter()
        self.t_first = self.t_last = None  # times of the first and the latest iteration
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._shown = False
        self._quiet = False
        self._thread = threading.Thread(target=self._refresh, daemon=True)
        self._thread.start()

    def line(self) -> str:
        """The current status line."""
        t = time.perf_counter() - self.t0
        parts = [f"{self.desc}: {self.stage_name}"]
        if self.n:
            rate = ""
            if self.n > 1 and self.t_first is not None and self.t_last > self.t_first:
                # over the iterations done: the rate stays put in the stages after them
                rate = f", {(self.n - 1) / (self.t_last - self.t_first):.1f} it/s"
            parts.append(f"{self.n}/{self.total}{rate}")
        parts.append(f"({t:.1f} s)")
        if self.postfix:
            parts.append(self.postfix)
        return " ".join(parts)

    def _emit(self) -> None:
        if self._quiet and not self.tty:
            return
        with self._lock:
            text = self.line()
            if self.tty:
                self.stream.write("\r\x1b[K" + text)
            else:
                self.stream.write(text + "\n")
            self.stream.flush()
            self._shown = True
            self._t_emit = time.perf_counter()

    def _refresh(self) -> None:
        while not self._stop.wait(min(self.interval, _TICK_S)):
            now = time.perf_counter()
            with self._lock:
                due = now - self._t_emit >= self.interval
                if self._quiet and not self.tty and now - self._t_stage >= self.quiet_after:
                    self._quiet, due = False, True  # a quiet stage that lasts: printed
            if due:
                self._emit()

    def stage(self, name: str, quiet: bool = False) -> None:
        """Start a stage: shown at once. A ``quiet`` stage (one that may still end in a
        one-line error, e.g. argument checks) is shown at once on a terminal only, off one
        after ``quiet_after`` seconds."""
        with self._lock:
            self._t_stage = time.perf_counter()
            self.stage_name, self._quiet = name, bool(quiet)
        self._emit()

    def update(self, n: int, postfix: str = "") -> None:
        """Iteration ``n`` done; the first one is shown at once."""
        first = self.n == 0 and n > 0
        now = time.perf_counter() - self.t0
        if first:
            self.t_first = now
            self.stage_name = "iterating"
        if int(n) != self.n:
            self.t_last = now
        self.n, self.postfix = int(n), postfix
        if first:
            self._emit()

    def __enter__(self):
        return self

    def __exit__(self, kind, value, tb) -> None:
        if kind is None:
            self.close()
            return
        self._stop.set()  # failed: no last state; on a terminal the error is left on its own
        self._thread.join()
        if self.tty and self._shown:
            self.stream.write("\r\x1b[K")
            self.stream.flush()

    def close(self) -> None:
        """Stop refreshing and print the last state (ending the terminal line); nothing when
        nothing was shown (a command that failed at once prints only its error)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join()
        if not self._shown:
            return
        self._emit()
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
