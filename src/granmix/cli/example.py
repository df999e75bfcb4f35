"""``granmix example``: list the shipped example data, or copy it where you can try it."""

from __future__ import annotations

import textwrap


def add_parser(sub):
    from . import HelpFormatter

    p = sub.add_parser(
        "example", formatter_class=HelpFormatter,
        help="list or copy the shipped example data (DEM dumps, a particles series, a curve)",
        description="Example data shipped with granmix, so that every command can be tried\n"
                    "without a DEM code: dumps of the rotating drum of examples/drum, their\n"
                    "particles series and a synthetic measured curve.\n\n"
                    "  granmix example list\n"
                    "  granmix example copy all mydata && cd mydata\n"
                    "  granmix fit curve.csv --quantity S,scale --lump-size 1000")
    actions = p.add_subparsers(dest="action", metavar="ACTION", required=True,
                               parser_class=type(p))
    actions.add_parser("list", help="the data sets, what they are, how they were made",
                       description="List the shipped data sets with a command to try on each.")
    c = actions.add_parser("copy", help="copy a data set (or all) into a folder",
                           description="Copy data set NAME (or 'all') into DIR, keeping its "
                                       "layout (the drum dumps go to DIR/drum/).")
    c.add_argument("name", metavar="NAME", help="a name from 'granmix example list', or all")
    c.add_argument("dir", metavar="DIR", help="destination folder (created if missing)")
    c.add_argument("--force", action="store_true", help="overwrite existing files")
    return p


def run(args) -> int:
    from .. import example_data

    if args.action == "list":
        for name, entry in example_data.manifest().items():
            kb = example_data.size(name) / 1024
            print(f"{name}  ({entry['kind']}, {len(entry['files'])} file(s), {kb:.0f} kB)")
            for line in textwrap.wrap(entry["description"], 88):
                print(f"    {line}")
            print(f"    made by: {entry['made_by']}")
            print(f"    try:     {entry['try']}")
        return 0
    copied = example_data.copy(args.name, args.dir, overwrite=args.force)
    print(f"copied {len(copied)} file(s) into {args.dir}")
    chosen = example_data.names() if args.name == "all" else [args.name]
    for name in chosen:
        print(f"  try (in {args.dir}): {example_data.manifest()[name]['try']}")
    return 0
