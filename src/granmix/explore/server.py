"""The explorer's web server: a Bokeh server on loopback, stopped cleanly by SIGINT/SIGTERM."""

from __future__ import annotations

import errno
import ipaddress
import signal
import sys

from ..errors import GranmixError

DEFAULT_PORT = 5006
DEFAULT_HOST = "127.0.0.1"


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and ``localhost``."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _check_port(host: str, port: int) -> None:
    """Refuse a port that is taken, before the server half-binds it."""
    import socket

    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise GranmixError(f"port {port} on {host} is in use: choose another with "
                                   "--port") from None
            raise GranmixError(f"cannot serve on {host}:{port}: {exc.strerror or exc}") \
                from None


def serve(*, port: int = DEFAULT_PORT, host: str = DEFAULT_HOST, open_browser: bool = True,
          data=None, log=None) -> int:
    """Serve the explorer at ``http://host:port/`` until SIGINT or SIGTERM.

    Parameters
    ----------
    port : int
        TCP port (an error names it when it is taken).
    host : str
        Address to bind: loopback by default. Any other address serves every machine that
        can reach it, with a warning.
    open_browser : bool
        Open the page in the default web browser.
    data : MeasuredSeries, optional
        A series overlaid in every session (``--data``).
    log : callable(str), optional
        Where the one-line messages go (default: stderr).

    Returns
    -------
    int
        0 after a clean stop.
    """
    from bokeh.application import Application
    from bokeh.application.handlers.function import FunctionHandler
    from bokeh.server.server import Server

    from .app import Explorer
    from .export import export_handler
    from .jobs import close_all

    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    if not 0 < port < 65536:
        raise GranmixError(f"port must be in 1..65535, got {port}")
    loopback = is_loopback(host)
    if loopback:
        origins = [f"{h}:{port}" for h in ("127.0.0.1", "localhost")]
    else:
        log(f"granmix: warning: serving on {host}, not loopback: anyone who can reach this "
            f"machine on port {port} can use the explorer and its CPU")
        origins = ["*"]

    _check_port(host, port)
    from .compute import start_warm_up

    # the solvers' imports, early: a computation interrupted while importing runs on
    start_warm_up()

    def make_document(doc):
        Explorer(doc, data)

    try:
        server = Server({"/": Application(FunctionHandler(make_document))}, port=port,
                        address=host, allow_websocket_origin=origins, num_procs=1,
                        extra_patterns=[(r"/export/(curves\.csv|commands\.sh)",
                                         export_handler())])
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise GranmixError(f"port {port} on {host} is in use: choose another with "
                               "--port") from None
        raise GranmixError(f"cannot serve on {host}:{port}: {exc.strerror or exc}") from None
    server.start()
    shown = f"[{host}]" if ":" in host else host
    url = f"http://{shown}:{port}/"
    log(f"granmix explore: serving at {url} (Ctrl-C to stop)")

    def shutdown():
        close_all()
        server.stop()
        server.io_loop.stop()

    def on_signal(signum, frame):
        server.io_loop.add_callback_from_signal(shutdown)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    if open_browser:
        import webbrowser

        server.io_loop.add_callback(lambda: webbrowser.open(url))
    try:
        server.io_loop.start()
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        close_all()
    log("granmix explore: stopped")
    return 0
