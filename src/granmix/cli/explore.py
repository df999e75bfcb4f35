"""``granmix explore``: the interactive explorer in the browser (Bokeh server)."""

from __future__ import annotations

DESCRIPTION = """\
Start the interactive explorer of the McCoy & Madras (2005) model in the web browser.

Move alpha, beta, C0_0, N, nu and lam on sliders, switch processes, choose the kernel and
the method, and watch C0, Cavg/Cavg_0 and C1 against theta with the validity horizon and
Table 1's long-time laws. Presets load the paper's figure families. A measured series
(--data, or an upload in the page) is overlaid and fitted as by `granmix fit`. The page's
address holds the whole view; the page exports the curves as CSV, the figures as PNG or
SVG, and the exact `granmix solve` command lines behind them.

Serves on 127.0.0.1 only unless --host says otherwise. Stop with Ctrl-C (or SIGTERM).
Needs the 'explore' extra: pip install 'granmix[explore]'.

examples:
  granmix explore
  granmix explore --data series.csv --port 5010
  granmix explore --no-browser --host 0.0.0.0    # reachable from other machines
"""


def add_parser(sub):
    from ..explore.server import DEFAULT_HOST, DEFAULT_PORT
    from . import HelpFormatter

    p = sub.add_parser("explore", formatter_class=HelpFormatter, description=DESCRIPTION,
                       help="interactive explorer in the web browser")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help="TCP port to serve on")
    p.add_argument("--host", default=DEFAULT_HOST,
                   help="address to bind; anything but loopback serves other machines too "
                        "(with a warning)")
    p.add_argument("--no-browser", action="store_true",
                   help="do not open the page in the web browser; just print its address")
    p.add_argument("--data", metavar="SERIES.csv", default=None,
                   help="measured series to overlay (read like `granmix fit DATA.csv`)")
    p.add_argument("--quantity", default="S", metavar="Q[,Q...]",
                   help="quantities of --data, as `granmix fit --quantity`")
    p.add_argument("--time-column", default="t", metavar="NAME",
                   help="time column of --data")
    return p


def run(args) -> int:
    from ..errors import GranmixError

    try:
        import bokeh  # noqa: F401
    except ModuleNotFoundError:
        raise GranmixError("the explorer needs Bokeh: pip install 'granmix[explore]'") from None
    from ..explore.compute import read_upload
    from ..explore.server import serve

    data = None
    if args.data is not None:
        data = read_upload(args.data, args.quantity, args.time_column)
    return serve(port=args.port, host=args.host, open_browser=not args.no_browser, data=data)
