"""Command-line interface ``granmix``: argument parsing only.

Each sub-command lives in its own module of this package, listed in :data:`COMMANDS`. A module
defines ``add_parser(subparsers)`` (returning its parser) and ``run(args) -> int``, which calls
one library function. Errors that a user can cause (:class:`~granmix.errors.GranmixError`)
become one line on stderr and exit status 2, with no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from ..errors import GranmixError

#: Sub-command modules, in the order ``granmix --help`` lists them.
COMMANDS = ("solve", "paper", "distribution", "fit", "particles", "map", "example", "explore")


class ArgumentParser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line and exit status 2."""

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Show defaults (except unset ones) and keep the description's line breaks."""

    def _get_help_string(self, action):
        if action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)


def build_parser() -> ArgumentParser:
    """The ``granmix`` parser with every available sub-command."""
    from .. import __version__

    parser = ArgumentParser(
        prog="granmix", formatter_class=HelpFormatter,
        description="Cluster kinetics of granular mixing (McCoy & Madras, AIChE J. 2005).\n"
                    "Solve the population-balance model, reproduce the paper, fit measured\n"
                    "mixing curves and measure tracer clusters in DEM snapshots.")
    parser.add_argument("--version", action="version", version=f"granmix {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=ArgumentParser)
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"{__name__}.{name}":
                continue
            raise
        p = mod.add_parser(sub)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``granmix`` command; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args._run(args) or 0)
    except GranmixError as exc:
        print(f"granmix {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("granmix: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
