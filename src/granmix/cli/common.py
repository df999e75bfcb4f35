"""Shared pieces of the sub-commands: the model's parameters, the θ grid, option types that
check values at parse time (output paths, finite numbers, bounded integers), and the signal
and warning handling every command runs under (used by :func:`granmix.cli.main`)."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
import time
import warnings

from ..errors import ParameterError
from ..kernels import KERNELS
from ..model import PROCESSES, MixingModel


def add_model_arguments(parser, *, exponents: bool = True) -> None:
    """The dimensionless parameters of :class:`~granmix.model.MixingModel` as options."""
    g = parser.add_argument_group("model (dimensionless, Eq. 22)")
    if exponents:
        g.add_argument("--nu", type=finite_float, default=0.0,
                       help="mass exponent of the breakage rate, k_b ∝ x^nu (>= 0)")
        g.add_argument("--lam", type=finite_float, default=0.0,
                       help="mass exponent of attachment/detachment, k_d ∝ x^lam (>= 0; "
                            "2/3 = detachment at the cluster surface)")
    g.add_argument("--alpha", type=finite_float, default=10.0,
                   help="aggregation rate relative to detachment, alpha = k_a/(kappa_g x_m^lam)")
    g.add_argument("--beta", type=finite_float, default=0.05,
                   help="breakage rate relative to detachment, beta = kappa_b x_m^(nu-lam)/kappa_d")
    g.add_argument("--daughters", "-N", type=bounded_int(MAX_DAUGHTERS), default=2,
                   metavar="N",
                   help="fragments per breakage event (integer >= 2)")
    g.add_argument("--kernel", choices=KERNELS, default="product",
                   help="fragmentation kernel: power-law product (Eq. 5a), power-law sum "
                        "(Eq. 5b), random-binary (N=2, q=1) or equal (N equal fragments)")
    g.add_argument("--q", type=finite_float, default=1.0,
                   help="kernel shape q > 0 (larger q: more equal fragments)")
    g.add_argument("--c00", type=finite_float, default=1e-4,
                   help="initial scaled cluster number C0_0 = 1/(particles per lump "
                        "relative to m_f)")
    g.add_argument("--c10", type=finite_float, default=1.0,
                   help="initial scaled cluster mass C1_0 (1 in the paper)")
    for p in PROCESSES:
        g.add_argument(f"--no-{p}", dest=f"no_{p}", action="store_true",
                       help=f"switch {p} off (for benchmarks)")


def model_from_args(args, **overrides) -> MixingModel:
    """Build the validated model from parsed options."""
    kw = dict(alpha=args.alpha, beta=args.beta, daughters=args.daughters, kernel=args.kernel,
              q=args.q, c00=args.c00, c10=args.c10)
    if hasattr(args, "nu"):
        kw.update(nu=args.nu, lam=args.lam)
    for p in PROCESSES:
        kw[p] = not getattr(args, f"no_{p}", False)
    if args.kernel in ("random-binary", "equal") and args.q == 1.0:
        kw.pop("q")
    kw.update(overrides)
    return MixingModel(**kw)


def add_theta_arguments(parser, *, default_max: float | None = None,
                        max_points: int | None = None) -> None:
    """The θ grid: an explicit list, or --theta-max/--points [--log [--theta-min]]."""
    g = parser.add_argument_group("time grid (dimensionless theta = t kappa_d x_m^lam)")
    g.add_argument("--theta", metavar="T1,T2,...",
                   help="explicit comma-separated, increasing list of theta values")
    g.add_argument("--theta-max", type=finite_float, default=default_max,
                   help="last theta of a generated grid")
    g.add_argument("--points", type=bounded_int(max_points or MAX_POINTS), default=101,
                   help="number of grid points (with --log: besides theta = 0)")
    g.add_argument("--log", action="store_true",
                   help="geometric grid from --theta-min to --theta-max, plus theta = 0")
    g.add_argument("--theta-min", type=finite_float, default=None,
                   help="first positive theta of a --log grid (default: a hundredth of the "
                        "fastest initial time scale of the model, at most 1e-4 x theta-max)")


def theta_from_args(args, model: MixingModel | None = None):
    """The θ grid of the parsed options (a ``--log`` grid's default start from ``model``)."""
    from ..solvers import theta_grid

    if args.theta is not None:
        if args.theta_max is not None and args.theta_max != getattr(args, "_theta_default", None):
            raise ParameterError("give either --theta or --theta-max, not both")
        try:
            return [float(v) for v in args.theta.split(",") if v.strip()]
        except ValueError:
            raise ParameterError(f"--theta must be comma-separated numbers, got {args.theta!r}") \
                from None
    if args.theta_max is None:
        raise ParameterError("give --theta T1,T2,... or --theta-max T")
    return theta_grid(args.theta_max, args.points, log=args.log, theta_min=args.theta_min,
                      model=model)


def add_solver_options(group, methods="auto", *, applies: str = "") -> None:
    """``--option NAME=VALUE`` (repeatable): solver options checked against the declarations
    of ``methods`` (:func:`granmix.solvers.validate_options`), as ``granmix solve`` derives
    its flags from them. The help lists the names each method declares."""
    from ..solvers.base import solvers_of

    names = "; ".join(f"{s.name}: {s.option_names(command_line=True)}"
                      for s in solvers_of(methods))
    group.add_argument("--option", action="append", type=solver_option, default=None,
                       dest="solver_options", metavar="NAME=VALUE",
                       help=f"an option of the solver{applies}, as the method declares it "
                            "(granmix solve --help gives each one's meaning, default and "
                            f"range); repeat for several. Names: {names}".replace("%", "%%"))


def solver_option(text: str) -> tuple[str, object]:
    """A ``NAME=VALUE`` of ``--option``: the name (dashes as underscores) and the value as a
    Python literal (:func:`literal_value`), for the solver's declaration to check."""
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name.strip().replace("-", "_"), literal_value(value)


def literal_value(text: str):
    """A command-line value as the literal it spells: an exact int, a float, True, False or
    None; any other text stays a string (a choice, a path)."""
    word = text.strip()
    words = {"true": True, "yes": True, "on": True, "false": False, "no": False,
             "off": False, "none": None, "null": None}
    if word.lower() in words:
        return words[word.lower()]
    for kind in (int, float):  # integers stay exact (seeds beyond 2^53), then 1e6, 0.5
        try:
            return kind(word)
        except ValueError:
            pass
    return word


def solver_options_from_args(args, methods) -> dict:
    """The ``--option`` values of the parsed command line, validated for ``methods``."""
    from ..solvers import validate_options

    given = dict(getattr(args, "solver_options", None) or [])
    return validate_options(methods, given, command_line=True)


def add_strict_argument(group, written: str) -> None:
    """``--strict``: exit status 1 when the result is not a success
    (:func:`granmix.cli.solve.exit_status`); ``written`` says what is still written."""
    group.add_argument("--strict", action="store_true",
                       help="exit with status 1 when the result is not a success (a truncated "
                            f"grid, an early stop); {written} still written")


def warn(message: str) -> None:
    """One warning line on stderr."""
    print(f"granmix: warning: {message}", file=sys.stderr)


# ---------------------------------------------------------------------------------------------
# Option types: refuse bad values at parse time (one line, exit 2), before any work is done.

#: Largest number of fragments per breakage event the CLI accepts.
MAX_DAUGHTERS = 10**6
#: Largest number of θ grid points the CLI accepts (each point is a row of the output).
MAX_POINTS = 10**6

#: File extensions of the outputs (lower case, with the dot).
FIGURE_EXTENSIONS = (".png", ".svg", ".pdf", ".jpg", ".jpeg", ".tif", ".tiff", ".webp",
                     ".eps", ".ps")
NETCDF_EXTENSIONS = (".nc",)


def finite_float(text: str) -> float:
    """A float option that must be finite (``inf`` and ``nan`` are refused)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def bounded_int(high: int, low: int | None = None):
    """An integer option type refusing values above ``high`` (and below ``low`` if given).

    Only the extremes are refused here; the library's validators give the reasons for the
    other values.
    """

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value > high:
            raise argparse.ArgumentTypeError(f"must be at most {high}, got {text}")
        if low is not None and value < low:
            raise argparse.ArgumentTypeError(f"must be at least {low}, got {text}")
        return value

    parse.__name__ = "int"
    return parse


class OutputPath(str):
    """An output path that was checked at parse time (see :func:`output_file`)."""


def output_file(*extensions: str, stdout: bool = False):
    """An argparse ``type=`` for an output file, checked when the command line is parsed.

    The directory must exist and be writable, the path must not be a directory and, if
    ``extensions`` are given (``".nc"``, ``".png"``, ...), its extension must be one of them.
    With ``stdout=True``, ``-`` means standard output.
    """
    from ..io import check_output_path

    known = tuple(e.lower() for e in extensions) or None

    def parse(text: str) -> str:
        if stdout and text == "-":
            return text
        try:
            check_output_path(text, known)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return OutputPath(text)

    parse.__name__ = "output file"
    return parse


def output_directory(text: str) -> str:
    """An argparse ``type=`` for an output folder that the command creates if missing.

    The folder, if it exists, must be a writable directory; if not, its nearest existing
    parent must be.
    """
    path = os.path.abspath(text) if text.strip() else ""
    if not path:
        raise argparse.ArgumentTypeError("empty output directory")
    probe = path
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise argparse.ArgumentTypeError(f"cannot write into {text!r}: {probe!r} is a file, "
                                         "not a directory")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"cannot write into {text!r}: {probe!r} is not "
                                         "writable")
    return OutputPath(text)


# ---------------------------------------------------------------------------------------------
# Warnings: only granmix's own UserWarnings reach the user; library warnings are kept off
# stderr (shown with --debug).


@contextlib.contextmanager
def user_warnings(debug: bool = False):
    """Route Python warnings raised while a command runs.

    A ``UserWarning`` issued from granmix's own code is meant for the user and becomes one
    ``granmix: warning:`` line. Every other warning (numpy's RuntimeWarning, scipy's
    integration warnings, deprecations) is an implementation detail: dropped, or shown in
    full with ``debug``.
    """
    package = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

    def show(message, category, filename, lineno, file=None, line=None):
        ours = os.path.abspath(str(filename)).startswith(package + os.sep)
        if ours and issubclass(category, UserWarning) and not debug:
            warn(" ".join(str(message).split()))
        elif debug:
            sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))

    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = show
        yield


# ---------------------------------------------------------------------------------------------
# Signals: SIGINT and SIGTERM stop the command at once, end its worker processes, remove its
# partial outputs and exit 130 / 143 with one line.

#: Seconds a worker gets to end after SIGTERM before it is killed.
WORKER_GRACE = 1.0


def descendants(pid: int | None = None) -> list[int]:
    """PIDs of every process descended from ``pid`` (default: this process), children first."""
    pid = os.getpid() if pid is None else pid
    try:
        import psutil
    except ImportError:  # pragma: no cover - psutil comes with the dask extra
        psutil = None
    if psutil is not None:
        try:
            return [p.pid for p in psutil.Process(pid).children(recursive=True)]
        except psutil.Error:
            return []
    parents: dict[int, list[int]] = {}
    for entry in os.listdir("/proc") if os.path.isdir("/proc") else ():
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            parents.setdefault(ppid, []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        kids = parents.get(todo.pop(), [])
        out += kids
        todo += kids
    return out


def _alive(pid: int) -> bool:
    try:
        done, _ = os.waitpid(pid, os.WNOHANG)  # reap our own children
        if done == pid:
            return False
    except ChildProcessError:
        pass
    except OSError:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:  # a zombie is as good as gone
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return True


def is_resource_tracker(pid: int) -> bool:
    """Whether ``pid`` is multiprocessing's resource tracker (told by its command line)."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return b"multiprocessing.resource_tracker" in f.read()
    except OSError:
        pass
    try:
        import psutil

        return "multiprocessing.resource_tracker" in " ".join(psutil.Process(pid).cmdline())
    except Exception:  # noqa: BLE001 - no psutil, or the process is gone
        return False


def _stop(pids) -> None:
    """Freeze, then kill: none reacts to another's end (a Dask nanny would log and restart)."""
    for sig in (signal.SIGSTOP, signal.SIGKILL):
        for p in pids:
            with contextlib.suppress(OSError):
                os.kill(p, sig)


def end_workers(grace: float = WORKER_GRACE) -> int:
    """End every descendant process (pool workers, Dask nannies and workers) at once.

    The workers are frozen (SIGSTOP) and then killed (SIGKILL): they hold no state worth
    saving. Processes that appear meanwhile (a pool or a Dask nanny replacing a worker) are
    ended as they appear, for up to ``grace`` seconds. multiprocessing's resource tracker is
    ended last, once no worker is left: a worker that outlived it would start a tracker of its
    own, which reports the others' semaphores with tracebacks. Returns how many worker
    processes were ended (the tracker is not counted).
    """
    ended: set[int] = set()
    trackers: set[int] = set()
    deadline = time.monotonic() + grace
    while True:
        new = [p for p in descendants() if p not in ended and p not in trackers]
        trackers.update(p for p in new if is_resource_tracker(p))
        new = [p for p in new if p not in trackers]
        _stop(new)
        ended.update(new)
        if (not new and not any(_alive(p) for p in ended)) or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    _stop(trackers)
    deadline = time.monotonic() + 0.5
    while time.monotonic() < deadline and any(_alive(p) for p in trackers):
        time.sleep(0.01)
    return len(ended)


def _stderr_off() -> int | None:
    """Point file descriptor 2 at the null device for the rest of this process; return a
    duplicate of the real stderr (None if there is none). Processes started from now on (a
    worker a Dask nanny restarts, a resource tracker such a worker starts) inherit the null
    device, so that only granmix's own final line reaches the user."""
    from .. import io

    with contextlib.suppress(Exception):
        sys.stderr.flush()
    try:
        real = os.dup(io.real_stderr())  # fd 2 itself may be on the null device already
    except OSError:
        return None
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 2)
    os.close(null)
    return real


@contextlib.contextmanager
def interrupts(prog: str = "granmix"):
    """Run a command so that SIGINT or SIGTERM end it cleanly within a second or two.

    On the signal, the handler ends every process the command started (found as this
    process's descendants, so pools and Dask local clusters need no registration), removes
    partial outputs (:func:`granmix.io.discard_partial_outputs`), prints one line and exits
    with 128 + the signal number (130 for SIGINT, 143 for SIGTERM) at once, without unwinding
    through numerical code. A forked worker that inherits the handler just exits. Outside the
    main thread (a server calling :func:`granmix.cli.main`) nothing is installed.
    """
    from .. import io

    owner = os.getpid()

    def handler(signum, frame):
        if os.getpid() != owner:  # a forked worker: leave the clean-up to the parent
            os._exit(128 + signum)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        real_stderr = _stderr_off()
        n = end_workers()
        io.discard_partial_outputs()
        name = signal.Signals(signum).name
        note = f"; ended {n} worker process(es)" if n else ""
        line = f"{prog}: interrupted by {name}{note}; no output written\n"
        with contextlib.suppress(Exception):
            if real_stderr is None:
                sys.stderr.write(line)
                sys.stderr.flush()
            else:
                os.write(real_stderr, line.encode())
        os._exit(128 + signum)

    try:
        previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
