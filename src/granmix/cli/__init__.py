"""Command-line interface ``granmix``: argument parsing and the one error funnel.

Each sub-command lives in its own module of this package, listed in :data:`COMMANDS`. A module
defines ``add_parser(subparsers)`` (returning its parser) and ``run(args) -> int``, which calls
one library function. :func:`main` runs it inside the shared mechanisms, so no sub-command
handles failures itself:

- exit 0: success; exit 2: a usage error, a bad parameter or file
  (:class:`~granmix.errors.GranmixError`), an unreadable input or unwritable output
  (:class:`OSError` naming a file): one line on stderr, no traceback;
- exit 3: an unexpected exception, i.e. a bug: one line naming it and where to report it;
  the traceback goes to a log file (or to stderr with ``--debug``);
- exit 130 / 143: interrupted by SIGINT / SIGTERM (see :func:`.common.interrupts`).

Every output file is written inside one :func:`granmix.io.transaction`: after a failure or an
interrupt no output of the run is left and no earlier file is clobbered. Python warnings from
numpy, scipy and other libraries are kept off stderr (shown with ``--debug``); a
``UserWarning`` raised by granmix itself is one ``granmix: warning:`` line.
"""

from __future__ import annotations

import argparse
import difflib
import errno
import importlib
import os
import re
import sys

from ..errors import GranmixError

#: Sub-command modules, in the order ``granmix --help`` lists them.
COMMANDS = ("solve", "paper", "distribution", "fit", "particles", "map", "example", "explore",
            "compare")

#: Exit statuses of the ``granmix`` command.
EXIT_OK, EXIT_USAGE, EXIT_BUG = 0, 2, 3

#: Where a user reports an internal error (exit status 3).
BUG_REPORT = "the granmix issue tracker (attach the log file)"


class ArgumentParser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line and exit status 2.

    An unknown option gets a "did you mean" suggestion from the parser's own options.
    """

    def error(self, message):  # noqa: D401 - argparse API
        message = " ".join(str(message).split())
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}{self._suggestion(message)}\n")

    def _suggestion(self, message: str) -> str:
        prefix = "unrecognized arguments: "
        choice = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
        if choice:  # a sub-command or a choice option (argparse lists the choices)
            close = difflib.get_close_matches(choice.group(1),
                                              re.findall(r"'([^']*)'", choice.group(2)), n=1)
            return f" (did you mean {close[0]}?)" if close else ""
        if not message.startswith(prefix):
            return ""
        known = self._all_options()
        for word in message[len(prefix):].split():
            if word.startswith("-"):
                flag = word.split("=", 1)[0]
                close = difflib.get_close_matches(flag, known, n=1, cutoff=0.6)
                if close:
                    return f" (did you mean {close[0]}?)"
        return ""

    def _all_options(self) -> list[str]:
        """Option strings of this parser and of the sub-command chosen on the command line."""
        options = [o for a in self._actions for o in a.option_strings]
        chosen = getattr(self, "_chosen_command", None)
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction) and chosen in action.choices:
                options += [o for a in action.choices[chosen]._actions for o in a.option_strings]
        return options


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Show defaults (except unset ones) and keep the description's line breaks."""

    def _get_help_string(self, action):
        if action.default is None or action.default is False \
                or action.default is argparse.SUPPRESS:
            return action.help
        return super()._get_help_string(action)


DEBUG_HELP = ("show the traceback of an internal error and every Python warning on stderr "
              "(also GRANMIX_DEBUG=1)")


def build_parser() -> ArgumentParser:
    """The ``granmix`` parser with every available sub-command."""
    from .. import __version__

    parser = ArgumentParser(
        prog="granmix", formatter_class=HelpFormatter,
        description="Cluster kinetics of granular mixing (McCoy & Madras, AIChE J. 2005).\n"
                    "Solve the population-balance model, reproduce the paper, fit measured\n"
                    "mixing curves and measure tracer clusters in DEM snapshots.\n\n"
                    "Exit status: 0 success, 2 bad usage, parameter or file (one line on\n"
                    "stderr), 3 internal error (a bug: please report it), 130/143 interrupted.")
    parser.add_argument("--version", action="version", version=f"granmix {__version__}")
    parser.add_argument("--debug", action="store_true", help=DEBUG_HELP)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=ArgumentParser)
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"{__name__}.{name}":
                continue
            raise
        p = mod.add_parser(sub)
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help=DEBUG_HELP)
        p.set_defaults(_run=mod.run)
    return parser


def _chosen_command(argv: list[str]) -> str | None:
    return next((a for a in argv if a in COMMANDS), None)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``granmix`` command; returns the exit status."""
    from .. import io
    from .common import interrupts, user_warnings

    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    parser._chosen_command = _chosen_command(argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a usage error returns 2; --help and --version exit as usual
        if exc.code in (0, None):
            raise
        return EXIT_USAGE
    if not getattr(args, "_run", None):
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    debug = bool(args.debug) or os.environ.get("GRANMIX_DEBUG", "") not in ("", "0")
    prog = f"granmix {args.command}"
    with interrupts(prog), user_warnings(debug):
        try:
            with io.transaction():
                return int(args._run(args) or 0)
        except GranmixError as exc:
            return _fail(prog, exc)
        except KeyboardInterrupt as exc:  # a command's own handler turned a signal into this
            return _interrupted(prog, exc)
        except OSError as exc:
            if exc.filename is None and exc.errno not in _ENVIRONMENT_ERRNOS:
                return _bug(prog, exc, debug)
            return _fail(prog, _os_message(exc))
        except MemoryError:
            return _fail(prog, "not enough memory for this problem; reduce its size (grid "
                               "points, --runs, --max-size, sizes of the map)")
        except RecursionError as exc:
            return _bug(prog, exc, debug)
        except Exception as exc:  # noqa: BLE001 - the funnel: an unexpected error is a bug
            return _bug(prog, exc, debug)


#: OSErrors without a file name that the environment, not granmix, causes.
_ENVIRONMENT_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM,
                       errno.EPIPE, errno.EMFILE, errno.ENFILE}


def _interrupted(prog: str, exc: KeyboardInterrupt) -> int:
    """End the workers and report an interrupt that unwound as KeyboardInterrupt."""
    import signal

    from .common import end_workers

    signum = signal.SIGTERM if str(exc) == f"signal {int(signal.SIGTERM)}" else signal.SIGINT
    n = end_workers()
    note = f"; ended {n} worker process(es)" if n else ""
    print(f"{prog}: interrupted by {signum.name}{note}", file=sys.stderr)
    return 128 + int(signum)


def _fail(prog: str, exc) -> int:
    text = " ".join(str(exc).split()) or type(exc).__name__
    print(f"{prog}: error: {text}", file=sys.stderr)
    return EXIT_USAGE


def _os_message(exc: OSError) -> str:
    reason = exc.strerror or str(exc) or type(exc).__name__
    return f"{exc.filename}: {reason}" if exc.filename is not None else reason


def _bug(prog: str, exc: BaseException, debug: bool) -> int:
    """One line naming an internal error; the traceback to stderr (debug) or to a log file."""
    import traceback

    text = "".join(traceback.format_exception(exc))
    tb = exc.__traceback__
    where = ""
    if tb is not None:
        last = traceback.extract_tb(tb)[-1]
        where = f" at {os.path.basename(last.filename)}:{last.lineno}"
    what = f"{type(exc).__name__}: {' '.join(str(exc).split())}"[:300]
    if debug:
        sys.stderr.write(text)
        place = "traceback above"
    else:
        place = f"traceback in {_write_log(prog, text)}"
    print(f"{prog}: internal error (a bug in granmix): {what}{where}; {place}; please "
          f"report it to {BUG_REPORT}", file=sys.stderr)
    return EXIT_BUG


def _write_log(prog: str, text: str) -> str:
    """Write a bug's traceback to a log file; return its path (or a note if that fails)."""
    import tempfile
    import time

    from .. import __version__

    base = os.environ.get("GRANMIX_LOG_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
        "granmix")
    header = (f"{prog} {' '.join(sys.argv[1:])}\ngranmix {__version__}, Python "
              f"{sys.version.split()[0]}, {time.strftime('%Y-%m-%d %H:%M:%S')}\n\n")
    for folder in (base, tempfile.gettempdir()):
        try:
            os.makedirs(folder, exist_ok=True)
            fd, path = tempfile.mkstemp(prefix="granmix-bug-", suffix=".log", dir=folder)
            with os.fdopen(fd, "w") as f:
                f.write(header + text)
            return path
        except OSError:
            continue
    return "(no log file could be written; rerun with --debug)"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
