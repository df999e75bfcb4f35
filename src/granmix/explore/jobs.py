"""Computations that a newer request supersedes: one :class:`Lane` per kind of view.

A lane runs at most one computation at a time, in a background thread, and keeps only the
newest request waiting: while the user drags a slider, the intermediate values that were
never started are dropped. A computation that a newer request (or the cancel button,
:meth:`Lane.cancel`) overtakes is stopped:

- in the lane's thread (closed forms, moments, QMOM, presets), by raising
  :class:`Superseded` in that thread, which Python does at the thread's next bytecode
  (``PyThreadState_SetAsyncExc``): inside the solver's right-hand side or its integrator's
  step loop, within milliseconds; a solver's own error handling does not catch it, as it
  is not an :class:`Exception`. A thread that is importing a module is left to finish
  (its result is dropped): the server imports the solvers as it starts
  (:func:`~.compute.warm_up`), so this is only the first solve of a process;
- in a separate process (the discrete and kmc methods, fits, maps), by ending the process.

Results and errors are handed to callbacks, which the explorer schedules onto its Bokeh
document.
"""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import sys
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


class Superseded(BaseException):  # noqa: N818 - not an error: a newer request came
    """Raised inside a lane's thread to stop the computation a newer request overtook.

    A :class:`BaseException`, so that a solver's ``except Exception`` does not turn it
    into a failed result.
    """


def _importing(thread: threading.Thread) -> bool:
    """True while ``thread`` loads a module (a first solve imports its modules).

    Only a module being loaded counts (``importlib._bootstrap._find_and_load``, which every
    import that loads one passes through): an exception there would leave it half made. A
    ``from package import name`` of a loaded package also runs importlib's Python code
    (``_handle_fromlist``) at every call, and a solve that was never stopped because a
    newer request came while it was there would run on (a solve's function imports on each
    call).
    """
    frame = sys._current_frames().get(thread.ident)
    while frame is not None:
        code = frame.f_code
        if code.co_filename.startswith("<frozen importlib") and \
                code.co_name.startswith("_find_and_load"):
            return True
        frame = frame.f_back
    return False


def _raise_in(thread: threading.Thread, exc_type: type[BaseException]) -> bool:
    """Make ``thread`` raise ``exc_type`` at its next Python bytecode, unless it is
    importing a module (which would then stay half made); True if it was asked to."""
    if _importing(thread):
        return False
    ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread.ident),
                                               ctypes.py_object(exc_type))
    return True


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
        self._running = None  # generation of the computation running in the thread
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
            self._stop_running()
            self._lock.notify()
            return self._generation

    def cancel(self) -> bool:
        """Drop the waiting request and stop a running slow one; True if there was one."""
        with self._lock:
            had = (self._pending is not None or self._running is not None
                   or self._running_slow is not None)
            self._generation += 1
            self._pending = None
            self._stop_running()
            return had

    @property
    def in_thread(self) -> bool:
        """True while a computation waits or runs in the lane's thread (not in a process)."""
        pending = self._pending
        return self._running is not None or (pending is not None and not pending[3])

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
            self._stop_running()
            self._lock.notify()
        if self in _ALL_LANES:
            _ALL_LANES.remove(self)

    # --- the worker ------------------------------------------------------------------------
    def _stop_running(self):
        """Stop the running computation (called with the lock held)."""
        p = self._process
        if p is not None:
            # no is_alive() here: the lane's thread polls the same process, and two threads
            # reaping one child race in multiprocessing (one may see a dead child "alive").
            # terminate() does nothing to a child already reaped.
            p.terminate()
        elif self._running is not None:
            # in the thread: only while it runs fn (self._running is cleared under the
            # lock), so the exception lands in fn or in _step's bookkeeping, never later.
            # During an import it runs on, and its result is dropped (_deliver).
            _raise_in(self._thread, Superseded)
            self._running = None

    def _loop(self):
        while True:
            try:
                if not self._step():
                    return
            except Superseded:  # overtaken: the newer request is pending already
                continue

    def _step(self) -> bool:
        """Run the next request; False once the lane is closed."""
        with self._lock:
            while self._pending is None and not self._closed:
                self._lock.wait()
            if self._closed:
                return False
            generation, fn, args, slow, info = self._pending
            self._pending = None
            # a slow computation's process is ended instead (_run_process checks first)
            self._running = None if slow else generation
        try:
            try:
                result = self._run_process(generation, fn, args, info) if slow else fn(*args)
            finally:
                with self._lock:
                    if self._running == generation:
                        self._running = None
        except Cancelled:
            return True
        except GranmixError as exc:
            self._deliver(generation, self.on_error, str(exc), info)
            return True
        except Exception as exc:  # noqa: BLE001 - shown in the page; the app keeps working
            traceback.print_exc()
            self._deliver(generation, self.on_error, f"{type(exc).__name__}: {exc}", info)
            return True
        self._deliver(generation, self.on_result, result, info)
        return True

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
