"""Computations that a newer request supersedes: one :class:`Lane` per kind of view.

A lane runs at most one computation at a time, in a background thread, and keeps only the
newest request waiting: while the user drags a slider, the intermediate values that were
never started are dropped, and the result of one that was overtaken is discarded. Slow work
(the discrete and kmc methods, fits, maps) runs in a separate process that a newer request
or the cancel button stops at once (:meth:`Lane.cancel`). Results and errors are handed to
callbacks, which the explorer schedules onto its Bokeh document.
"""

from __future__ import annotations

import multiprocessing as mp
import threading
import time
import traceback

from ..errors import GranmixError

#: Processes are started with "spawn": the server has threads, which "fork" would copy badly.
_CONTEXT = mp.get_context("spawn")
_ALL_LANES: list[Lane] = []


def _child(conn, fn, args):
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C stops the server, which stops us
    try:
        conn.send(("ok", fn(*args)))
    except GranmixError as exc:
        conn.send(("error", str(exc)))
    except Exception as exc:  # noqa: BLE001 - reported in the page, the server keeps running
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        conn.close()


class Cancelled(Exception):
    """The computation was overtaken by a newer request or cancelled."""


class Lane:
    """One queue of computations of one kind (main curve, comparison, fit, map).

    Parameters
    ----------
    name : str
        Shown in the progress indicator.
    on_result : callable(result, info)
        Called (in the lane's thread) with the result of the newest request.
    on_error : callable(message, info)
        Called with a one-line message when that request failed.
    on_busy : callable(busy: bool, info)
        Called when a slow computation starts and ends.
    """

    def __init__(self, name, on_result, on_error, on_busy=None):
        self.name = name
        self.on_result, self.on_error, self.on_busy = on_result, on_error, on_busy
        self._lock = threading.Condition()
        self._pending = None  # (generation, fn, args, slow, info)
        self._generation = 0
        self._process = None
        self._running_slow = None  # (started, info) of a running slow computation
        self._closed = False
        self._thread = threading.Thread(target=self._loop, name=f"granmix-explore-{name}",
                                        daemon=True)
        self._thread.start()
        _ALL_LANES.append(self)

    # --- requests --------------------------------------------------------------------------
    def submit(self, fn, args=(), *, slow: bool = False, info=None) -> int:
        """Ask for ``fn(*args)``; supersedes any earlier request. Returns its generation."""
        with self._lock:
            self._generation += 1
            self._pending = (self._generation, fn, args, slow, info)
            self._stop_process()
            self._lock.notify()
            return self._generation

    def cancel(self) -> bool:
        """Drop the waiting request and stop a running slow one; True if there was one."""
        with self._lock:
            had = self._pending is not None or self._running_slow is not None
            self._generation += 1
            self._pending = None
            self._stop_process()
            return had

    @property
    def busy(self):
        """(seconds running, info) of a running slow computation, or None."""
        r = self._running_slow
        return None if r is None else (time.monotonic() - r[0], r[1])

    def close(self) -> None:
        """Stop the lane's work and its thread."""
        with self._lock:
            self._closed = True
            self._generation += 1  # a computation still running is never delivered
            self._pending = None
            self._stop_process()
            self._lock.notify()
        if self in _ALL_LANES:
            _ALL_LANES.remove(self)

    # --- the worker ------------------------------------------------------------------------
    def _stop_process(self):
        p = self._process
        if p is not None and p.is_alive():
            p.terminate()

    def _loop(self):
        while True:
            with self._lock:
                while self._pending is None and not self._closed:
                    self._lock.wait()
                if self._closed:
                    return
                generation, fn, args, slow, info = self._pending
                self._pending = None
            try:
                result = self._run_process(generation, fn, args, info) if slow else fn(*args)
            except Cancelled:
                continue
            except GranmixError as exc:
                self._deliver(generation, self.on_error, str(exc), info)
                continue
            except Exception as exc:  # noqa: BLE001 - shown in the page; the app keeps working
                traceback.print_exc()
                self._deliver(generation, self.on_error, f"{type(exc).__name__}: {exc}", info)
                continue
            self._deliver(generation, self.on_result, result, info)

    def _deliver(self, generation, callback, value, info):
        with self._lock:
            current = generation == self._generation
        if current:
            callback(value, info)

    def _ended(self, generation, process):
        """A process that ended without an answer: stopped by us, or it crashed."""
        process.join(timeout=5)
        with self._lock:
            if generation != self._generation:
                raise Cancelled
        raise GranmixError(f"the {self.name} computation ended unexpectedly "
                           f"(exit code {process.exitcode})")

    def _run_process(self, generation, fn, args, info):
        parent, child = _CONTEXT.Pipe(duplex=False)
        with self._lock:
            if generation != self._generation:
                raise Cancelled
            self._process = _CONTEXT.Process(target=_child, args=(child, fn, args), daemon=True)
            self._process.start()
            process = self._process
            self._running_slow = (time.monotonic(), info)
        child.close()
        if self.on_busy:
            self.on_busy(True, info)
        try:
            while True:
                if parent.poll(0.05):
                    try:
                        status, value = parent.recv()
                    except EOFError:
                        self._ended(generation, process)
                    break
                if not process.is_alive() and not parent.poll(0):
                    self._ended(generation, process)
            process.join(timeout=5)
        finally:
            with self._lock:
                self._running_slow = None
                if self._process is process:
                    self._process = None
            parent.close()
            if self.on_busy:
                self.on_busy(False, info)
        if status == "error":
            raise GranmixError(value)
        return value


def close_all() -> None:
    """Stop every lane's running process (at server shutdown)."""
    for lane in list(_ALL_LANES):
        lane.close()
