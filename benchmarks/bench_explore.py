"""Latency of ``granmix explore``: a β slider move to the redrawn curve, through the browser.

Targets (issue 16): median < 100 ms for a closed-form or moment-ODE case, < 300 ms for a
QMOM case. Measured in headless Chromium (Debian's ``chromium``, Selenium): the page sets
the β slider's value through Bokeh's document API, the server solves and sends the new curve,
and the clock stops at the animation frame after all three plots have been repainted with
it. Baselines, measured in the same run: an empty round trip (a property change the server
applies without a callback, until its reply, plus one animation frame; interleaved with the
moves, so that both see the same load), and the solve alone (``compute_view``, in process,
no browser; wall and CPU time). Also per move: the server's messages that reached the page
before the redraw, and the CPU time of the page's main thread (from ``/proc``), which the
machine's load inflates far less than the latency.

Run: ``.venv/bin/python benchmarks/run_all.py explore`` (needs ``apt-get install chromium
chromium-driver``; reports the reason and measures nothing without them).
"""

from __future__ import annotations

import math
import os
import statistics
import tempfile
import time
import urllib.parse

from granmix.explore import browser
from granmix.explore.compute import compute_view
from granmix.explore.state import ExploreState, snap_log

#: (label, URL state, target ms).
CASES = (
    ("closed form, ν = λ = 0", {}, 100.0),
    ("moment ODEs, ν = 1, λ = 0", {"nu": "1.0"}, 100.0),
    ("moment ODEs, ν = λ = 1", {"nu": "1.0", "lam": "1.0"}, 100.0),
    ("QMOM, ν = 0, λ = 2/3", {"lam": repr(2 / 3)}, 300.0),
    ("QMOM, ν = 1, λ = 2/3", {"nu": "1.0", "lam": repr(2 / 3)}, 300.0),
)
#: log10 β values the slider visits, in turn.
BETAS = (-1.3, -1.0, -1.6, -0.8, -1.2, -1.9, -0.7, -1.4, -1.1, -1.7, -0.9, -1.5)
REPEATS = 2  # passes over BETAS


def _solve_ms(query: dict) -> tuple[float, float]:
    """Median wall and CPU milliseconds of the same solves in this process."""
    state = ExploreState.from_query(query)
    compute_view(state)  # warm-up
    wall, cpu = [], []
    for b in BETAS:
        s = state.with_(beta=snap_log(b))
        t0, c0 = time.perf_counter(), time.process_time()
        compute_view(s)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return 1e3 * statistics.median(wall), 1e3 * statistics.median(cpu)


def measure() -> list[dict]:
    rows = []
    proc, url = browser.start_server()
    profile = tempfile.TemporaryDirectory(prefix="granmix-bench-chromium-")
    driver = None
    try:
        driver = browser.chromium(profile.name)
        for label, query, target in CASES:
            browser.install_helpers(driver, url + "?" + urllib.parse.urlencode(query), 60)
            browser.set_and_wait(driver, "beta", "value", -1.25)  # warm-up
            load = os.getloadavg()[0]
            lat, ping, sent = [], [], []
            cpu0 = browser.page_cpu_seconds(driver)
            for _ in range(REPEATS):
                for b in BETAS:
                    ping.append(browser.ping(driver))
                    before = browser.patches(driver)
                    lat.append(browser.set_and_wait(driver, "beta", "value", b))
                    sent.append(browser.patches(driver) - before)
            cpu1 = browser.page_cpu_seconds(driver)
            page = None if None in (cpu0, cpu1) else 1e3 * (cpu1 - cpu0) / len(lat)
            lat.sort()
            rows.append({"label": label, "median": statistics.median(lat),
                         "p90": lat[math.ceil(0.9 * len(lat)) - 1], "n": len(lat),
                         "ping": statistics.median(ping), "solve": _solve_ms(query),
                         "messages": statistics.median(sent), "page_cpu": page,
                         "target": target, "load": (load, os.getloadavg()[0])})
    finally:  # the server stops whatever failed before
        try:
            if driver is not None:
                driver.quit()
        finally:
            browser.stop_server(proc)
            proc.stderr.close()
            profile.cleanup()
    return rows


def main() -> str:
    head = "## granmix explore: slider to redraw, through the browser (issue 16)\n"
    why = browser.missing_browser()
    if why is not None:
        return head + f"\nnot measured: {why}\n"
    load = os.getloadavg()[0]
    rows = measure()
    lines = [head,
             "Median and 90th percentile of the latency from a β slider change in headless "
             "Chromium to the animation frame after the three plots were repainted with the "
             f"new curve, over {len(BETAS)} × {REPEATS} moves per case (300 θ points, log grid "
             "to θ = 1e4), one move right after the other as in a drag. Baselines in the same "
             "run: an empty round trip to the server plus one frame, before each move "
             "(median), and the same solve in process, no browser (`compute_view`; its wall and "
             "CPU time: under load the CPU time is the quiet machine's). "
             "Messages: the server's document patches that reached the page by the redraw "
             "(median per move). Page CPU: the CPU time of the page's main thread (Chromium's "
             "renderer) per move, pings included, which the load inflates far less than the "
             f"wall times. Load average (1 min) at the start: {load:.1f}.\n",
             "| case | median ms | p90 ms | target | empty round trip ms | latency / round "
             "trip | solve alone ms (CPU) | messages | page CPU ms | load during |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ok = "met" if r["median"] < r["target"] else "**missed**"
        lines.append(f"| {r['label']} | {r['median']:.0f} | {r['p90']:.0f} | "
                     f"< {r['target']:.0f} ({ok}) | {r['ping']:.0f} | "
                     f"{r['median'] / max(r['ping'], 1e-3):.1f} | "
                     f"{r['solve'][0]:.1f} ({r['solve'][1]:.1f}) | "
                     f"{r['messages']:g} | "
                     f"{'–' if r['page_cpu'] is None else format(r['page_cpu'], '.0f')} | "
                     f"{r['load'][0]:.1f}–{r['load'][1]:.1f} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(main())
