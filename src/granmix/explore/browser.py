"""Drive the explorer in headless Chromium: the browser test's and the benchmark's tools.

:func:`start_server` runs ``granmix explore --no-browser`` on a free loopback port and
waits for its address; :func:`chromium` opens Debian's ``/usr/bin/chromium`` through
``/usr/bin/chromedriver`` with Selenium, headless and with a fresh profile. The page is
read through Bokeh's document API (``Bokeh.documents[0]``) and its view index
(``Bokeh.index``), not through the DOM, which Bokeh draws inside shadow roots.
"""

from __future__ import annotations

import os
import queue
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync",
                  "--window-size=1600,1000")


def missing_browser() -> str | None:
    """Why the browser cannot run here (None when chromium and chromedriver are present)."""
    for path, package in ((CHROMIUM, "chromium"), (CHROMEDRIVER, "chromium-driver")):
        if not os.access(path, os.X_OK):
            return f"{path} not found: apt-get install -y {package}"
    try:
        import selenium  # noqa: F401
    except ModuleNotFoundError:
        return "selenium is not installed"
    return None


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(*args: str, timeout: float = 60.0, env=None):
    """Start ``granmix explore --no-browser --port P *args`` on a free port; returns
    (process, url).

    The server's stderr is read by a thread from the start to the end (:func:`server_output`
    returns it): the wait for the address keeps its deadline even if the server prints
    nothing, and a server that prints a lot never blocks on a full pipe.
    """
    port = free_port()
    env = dict(os.environ if env is None else env)
    src = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.Popen([sys.executable, "-m", "granmix", "explore", "--no-browser",
                             "--port", str(port), *args], stderr=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, text=True, env=env)
    lines: queue.Queue = queue.Queue()
    proc.granmix_stderr = []
    proc.granmix_reader = threading.Thread(target=_read_lines, args=(proc, lines),
                                           name="granmix-explore-stderr", daemon=True)
    proc.granmix_reader.start()
    deadline = time.monotonic() + timeout
    while True:
        try:
            line = lines.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            break
        if line is None:  # the server ended
            break
        if "serving at " in line:
            return proc, line.split("serving at ", 1)[1].split()[0]
    proc.kill()
    proc.wait()
    raise RuntimeError("granmix explore did not start: " + server_output(proc))


def _read_lines(proc, lines: queue.Queue) -> None:
    try:
        for line in proc.stderr:
            proc.granmix_stderr.append(line)
            lines.put(line)
    except (OSError, ValueError):  # the caller closed the pipe
        pass
    finally:
        lines.put(None)


def server_output(proc, timeout: float = 60.0) -> str:
    """Everything a server of :func:`start_server` wrote to stderr (all of it once it has
    ended)."""
    if proc.poll() is not None:
        proc.granmix_reader.join(timeout)
    return "".join(proc.granmix_stderr)


def stop_server(proc, timeout: float = 60.0) -> int:
    """SIGTERM, then wait; returns the exit status (kills it if it does not stop).

    The wait is long: the server stops in about a second, but its interpreter's exit (the
    last garbage collection) took 13 s on a machine at load 23.
    """
    proc.terminate()
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        raise
    finally:
        reader = getattr(proc, "granmix_reader", None)
        if reader is not None:  # its last lines, before the caller closes the pipe
            reader.join(10)


def chromium(profile_dir: str | os.PathLike):
    """A headless Chromium WebDriver with a fresh profile in ``profile_dir``."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in CHROMIUM_FLAGS:
        opts.add_argument(flag)
    opts.add_argument(f"--user-data-dir={profile_dir}")
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    driver.execute_cdp_cmd("Page.addScriptToEvaluateOnNewDocument", {"source": SOCKET_TAP})
    driver.set_script_timeout(60)
    return driver


#: JavaScript helpers installed in the page: models by name, their data, and a wait for the
#: next change of a data source followed by two animation frames (the redraw).
HELPERS = r"""
window.gx = {
  doc() { return Bokeh.documents[0]; },
  model(name) { return Bokeh.documents[0].get_model_by_name(name); },
  column(name, col) { return Array.from(gx.model(name).data[col] || []); },
  ready() {
    if (!window.Bokeh || !Bokeh.documents || Bokeh.documents.length == 0) return false;
    const s = Bokeh.documents[0].get_model_by_name('main_source');
    return s != null && s.data.theta != null && s.data.theta.length > 0;
  },
  // The view of the model called `name` that is on the page (a rebuilt plot's old model
  // stays in the document for a moment, under the same name).
  view(name) {
    for (const m of Bokeh.documents[0].all_models) {
      if (m.name == name) {
        const view = Bokeh.index.find_one(m);
        if (view != null) return view;
      }
    }
    return null;
  },
  rendered(name) {
    const view = gx.view(name);
    if (view == null) return false;
    const r = view.el.getBoundingClientRect();
    return view.has_finished() && r.width > 0 && r.height > 0;
  },
  // Calls done(ms since now) once `name` has changed, every plot in `plots` has repainted
  // after that change, and the next animation frame has begun (the repainted frame is
  // on screen by then).
  next_redraw(name, plots, done) {
    const src = gx.model(name);
    const t0 = performance.now();
    const views = plots.map((p) => gx.view(p));
    const handler = () => {
      src.change.disconnect(handler);
      let waiting = views.length;
      for (const view of views) {
        const painted = () => {
          view.repainted.disconnect(painted);
          if (--waiting == 0)
            requestAnimationFrame(() => done(performance.now() - t0));
        };
        view.repainted.connect(painted);
      }
    };
    src.change.connect(handler);
    return t0;
  },
  // An empty round trip: a property change the server applies without a callback, until
  // its reply arrives, and then the next animation frame (the baseline of a redraw).
  ping(done) {
    const t0 = performance.now();
    gx_socket.on_ok = () => {
      gx_socket.on_ok = null;
      requestAnimationFrame(() => done(performance.now() - t0));
    };
    const m = gx.model('url_state');
    m.tags = [(m.tags[0] || 0) + 1];
  },
};
"""
#: Installed before the page's scripts (CDP): calls ``gx_socket.on_ok`` when the server
#: acknowledges a message (Bokeh's "OK" reply to a document patch), and counts the server's
#: document patches (``gx_socket.patches``).
SOCKET_TAP = r"""
window.gx_socket = {on_ok: null, patches: 0};
const GxSocket = window.WebSocket;
window.WebSocket = function (...args) {
  const ws = new GxSocket(...args);
  ws.addEventListener('message', (ev) => {
    if (typeof ev.data != 'string') return;
    if (ev.data.includes('"msgtype": "PATCH-DOC"')) gx_socket.patches++;
    if (ev.data.includes('"msgtype": "OK"') && gx_socket.on_ok) gx_socket.on_ok();
  });
  return ws;
};
window.WebSocket.prototype = GxSocket.prototype;
Object.assign(window.WebSocket, GxSocket);
"""
#: The three plots of the curves tab.
PLOTS = ("plot_C0", "plot_Cavg_norm", "plot_C1")


def install_helpers(driver, url: str, timeout: float = 30.0) -> None:
    """Load ``url`` and wait for the first curve; installs :data:`HELPERS` as ``gx``."""
    driver.get(url)
    wait_for(driver, "return !!(window.Bokeh && Bokeh.documents && Bokeh.documents.length)",
             timeout)
    driver.execute_script(HELPERS)
    wait_for(driver, "return gx.ready()", timeout)


def wait_for(driver, script: str, timeout: float = 30.0, poll: float = 0.05):
    """Poll a JavaScript expression until it returns a truthy value; returns it."""
    deadline = time.monotonic() + timeout
    while True:
        value = driver.execute_script(script)
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out waiting for: {script}")
        time.sleep(poll)


def set_and_wait(driver, model: str, prop: str, value, source: str = "main_source",
                 plots=PLOTS) -> float:
    """Set ``model.prop = value`` in the page and wait until ``source`` has changed and
    every one of ``plots`` has been repainted with it.

    Returns the milliseconds from the change to the animation frame after the last
    repaint (the slider-event-to-redraw latency).
    """
    return driver.execute_async_script(
        "const done = arguments[arguments.length - 1];"
        f"gx.next_redraw({source!r}, {list(plots)!r}, done);"
        f"gx.model({model!r})[{prop!r}] = arguments[0];", value)


def patches(driver) -> int:
    """How many document patches the server has sent to the page so far."""
    return driver.execute_script("return gx_socket.patches")


def _proc_stat(pid: str) -> list[str]:
    with open(f"/proc/{pid}/task/{pid}/stat") as f:  # the main thread's
        return f.read().rsplit(")", 1)[1].split()


def page_cpu_seconds(driver) -> float | None:
    """CPU seconds used so far by the main thread of the busiest renderer process that
    ``driver``'s Chromium started (the page's; Linux ``/proc``), or None where that cannot
    be read.

    Unlike the latency, this hardly grows with the machine's load: the benchmark reports it
    per move beside the wall times.
    """
    try:
        root = driver.service.process.pid
        stats = {}
        for pid in os.listdir("/proc"):
            if pid.isdigit():
                try:
                    stats[pid] = _proc_stat(pid)
                except OSError:
                    continue
    except (AttributeError, OSError):
        return None
    children: dict[str, list[str]] = {}
    for pid, fields in stats.items():
        children.setdefault(fields[1], []).append(pid)
    ticks, best, todo = os.sysconf("SC_CLK_TCK"), None, [str(root)]
    while todo:
        pid = todo.pop()
        todo += children.get(pid, [])
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                if b"--type=renderer" not in f.read():
                    continue
        except OSError:
            continue
        fields = stats.get(pid)
        if fields is not None:
            seconds = (int(fields[11]) + int(fields[12])) / ticks
            best = seconds if best is None else max(best, seconds)
    return best


def ping(driver) -> float:
    """Milliseconds of an empty round trip to the server and one animation frame."""
    return driver.execute_async_script("gx.ping(arguments[arguments.length - 1]);")
