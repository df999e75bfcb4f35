"""``granmix explore`` in a real browser: headless Chromium (Debian's ``chromium`` and
``chromium-driver``) driven by Selenium.

The page is read through Bokeh's document API (``Bokeh.documents[0]``) and its view index,
since Bokeh draws its widgets inside shadow roots; the file upload goes through the real
``<input type=file>`` inside the FileInput's shadow root. Every number read from the page is
compared with ``granmix solve`` or ``granmix fit`` run apart.
"""

from __future__ import annotations

import math
import shlex
import threading
import time
import urllib.request
from concurrent.futures import Future
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from granmix.cli import main as cli_main
from granmix.errors import GranmixError
from granmix.explore import browser

REASON = browser.missing_browser()
pytestmark = [pytest.mark.system,
              pytest.mark.skipif(REASON is not None, reason=f"no headless browser: {REASON}")]



def example_series() -> Path:
    """The docs' example particles series where the package ships it, else the test copy
    (both made by ``granmix particles`` from drum snapshots)."""
    try:
        from granmix import example_data

        return Path(example_data.path("drum-series"))
    except (ImportError, GranmixError):
        return Path(__file__).parent / "data" / "explore" / "drum_series.csv"


DATA = example_series()
#: Seconds the page's fit and the reference fit may take (both at once, beside the browser
#: and the server): each took over 600 s at a load average of 23 on 2 cores.
FIT_TIMEOUT = 1800


def solve_csv(tmp_path, *args: str) -> dict[str, np.ndarray]:
    """``granmix solve ARGS`` (the CLI, in process), its CSV read back."""
    out = tmp_path / "solve.csv"
    assert cli_main(["solve", *args, "-o", str(out)]) == 0
    lines = out.read_text().splitlines()
    names = lines[0].split(",")
    values = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    return {n: values[:, i] for i, n in enumerate(names)}


def shadow_input(driver, model: str, css: str):
    """An element inside the shadow root of a Bokeh widget's view."""
    from selenium.webdriver.common.by import By

    el = driver.execute_script("return Bokeh.index.find_one(gx.model(arguments[0])).el", model)
    return el.shadow_root.find_element(By.CSS_SELECTOR, css)


def page_curve(driver, source="main_source"):
    return {c: np.array(driver.execute_script(f"return gx.column('{source}', '{c}')"),
                        dtype=float) for c in ("theta", "C0", "C1", "Cavg_norm")}


def reference_fit():
    """``granmix fit`` of the example series, run apart from the page (with its defaults)."""
    from granmix.fit import fit, read_series

    return fit(read_series(DATA, "S"), progress=False)


def in_background(fn) -> Future:
    """``fn()`` on a daemon thread: a failed test does not wait for it to finish."""
    future = Future()

    def run():
        try:
            future.set_result(fn())
        except BaseException as exc:  # noqa: BLE001 - handed to the test through the future
            future.set_exception(exc)

    threading.Thread(target=run, name="reference-fit", daemon=True).start()
    return future


#: Clicks the "current" entry of the C1 plot's legend twice; the current curve's visibility
#: after each click.
LEGEND_CLICKS = """
const done = arguments[arguments.length - 1];
const plot = gx.view('plot_C1').model;
const legend = Bokeh.index.find_one(plot.center.find((r) => r.items != null));
const entry = legend.entries.find((e) => e.label == 'current');
const curve = plot.renderers.find((r) => r.data_source === gx.model('main_source')
                                         && r.glyph.y?.field == 'C1');
const seen = [];
const click = (then) => {
  entry.el.dispatchEvent(new PointerEvent('pointerdown', {bubbles: true}));
  setTimeout(() => { seen.push(curve.visible); then(); }, 50);
};
click(() => click(() => done(seen)));
"""


#: The ``<a>`` of the export text whose address starts with /export/NAME.
EXPORT_LINK = """
const view = Bokeh.index.find_one(gx.model('export'));
return view.el.querySelector(`a[href^="/export/${arguments[0]}"]`);
"""
#: The ``granmix solve`` line the export text shows.
SHOWN_COMMAND = """
const d = document.createElement('div');
d.innerHTML = gx.model('export').html;
return d.querySelector('pre').textContent.trim();
"""
#: True once the C1 plot on the page draws with the BACKEND output backend and is rendered.
BACKEND_IS = """
const view = gx.view('plot_C1');
return view != null && view.canvas_view.model.output_backend == 'BACKEND'
  && gx.rendered('plot_C1') && gx.model('main_source').data.theta.length > 0;
"""
#: The save tool's button of a plot's toolbar (the element a user clicks).
SAVE_BUTTON = """
const toolbar = Bokeh.index.find_one(gx.view(arguments[0]).model.toolbar);
for (const view of toolbar._tool_button_views.values())
  if (view.model.tool.type == 'SaveTool') return view.el;
return null;
"""
#: The plot's frame (CSS pixels in the plot) and its x and y ranges.
FRAME = """
const view = gx.view(arguments[0]);
const {x, y, width, height} = view.frame.bbox;
const [xr, yr] = [view.model.x_range, view.model.y_range];
return {x, y, width, height, x0: xr.start, x1: xr.end, start: yr.start, end: yr.end};
"""


def downloaded(folder: Path, name: str, timeout: float = 60.0) -> Path:
    """The file ``name`` once the browser has finished writing it into ``folder``."""
    deadline = time.monotonic() + timeout
    path = folder / name
    while not path.exists() or (folder / (name + ".crdownload")).exists():
        assert time.monotonic() < deadline, f"no download {name}: {sorted(folder.iterdir())}"
        time.sleep(0.1)
    return path


def save_figure(driver, folder: Path, plot: str, name: str) -> Path:
    """Click the save tool of ``plot``; the downloaded file (which must be new)."""
    assert not (folder / name).exists()
    driver.execute_script(SAVE_BUTTON, plot).click()
    return downloaded(folder, name)


def check_png(path: Path) -> None:
    """A PNG of the whole plot: its size, the current curve's colour and the axes' text."""
    from PIL import Image

    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(path) as image:
        rgb = np.asarray(image.convert("RGB")).astype(int)
    assert rgb.shape[:2] == (420, 400)  # the plot's height and width (pixel ratio 1)
    curve = (np.abs(rgb - [0x1F, 0x3B, 0x73]).sum(axis=2) < 30).sum()
    text = (np.abs(rgb - [0x44, 0x44, 0x44]).sum(axis=2) < 30).sum()  # tick labels, title
    assert curve > 300 and text > 100, (curve, text)


def check_svg(driver, path: Path, curve: dict) -> None:
    """An SVG document whose path of the current curve has a vertex per row of ``curve``
    that a log axis can show (θ > 0: not the first, θ = 0), at the pixels of its θ and C1,
    and that holds the plot's title."""
    import xml.etree.ElementTree as ET

    root = ET.parse(path).getroot()
    assert root.tag == "{http://www.w3.org/2000/svg}svg"
    assert (root.get("width"), root.get("height")) == ("400", "420")
    texts = [e.text or "" for e in root.iter("{http://www.w3.org/2000/svg}text")]
    assert any("intensity of segregation" in t for t in texts)
    paths = [e.get("d") for e in root.iter("{http://www.w3.org/2000/svg}path")
             if e.get("stroke") == "#1f3b73" and e.get("d", "").count("L") > 10]
    assert len(paths) == 1, len(paths)
    xy = np.array([float(v) for v in paths[0].replace("M", " ").replace("L", " ").split()])
    x, y = xy[0::2], xy[1::2]
    shown = (curve["theta"] > 0) & (curve["C1"] > 0)
    assert len(x) == shown.sum()
    f = driver.execute_script(FRAME, "plot_C1")
    x0, x1 = math.log10(f["x0"]), math.log10(f["x1"])
    expect_x = f["x"] + (np.log10(curve["theta"][shown]) - x0) / (x1 - x0) * f["width"]
    lo, hi = math.log10(f["start"]), math.log10(f["end"])
    expect_y = f["y"] + (hi - np.log10(curve["C1"][shown])) / (hi - lo) * f["height"]
    inside = (expect_y >= f["y"]) & (expect_y <= f["y"] + f["height"])
    assert inside.sum() > 100
    np.testing.assert_allclose(x[inside], expect_x[inside], atol=1.5)
    np.testing.assert_allclose(y[inside], expect_y[inside], atol=1.5)


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    # the reference fit (the slowest step) runs beside the server, the browser and the page's
    # own fit, which the test starts first and reads last
    reference = in_background(reference_fit)
    proc, url = browser.start_server()
    try:
        driver = browser.chromium(tmp_path_factory.mktemp("chromium-profile"))
        try:
            browser.install_helpers(driver, url, timeout=60)
            yield driver, url, reference
        finally:
            driver.quit()
    finally:  # the server stops whatever failed before
        rc = browser.stop_server(proc)
        proc.stderr.close()
    assert rc == 0, browser.server_output(proc)


def test_explorer_in_chromium(page, tmp_path, capsys, monkeypatch):
    driver, url, reference = page

    # --- it renders the three plots ---------------------------------------------------
    for q in ("C0", "Cavg_norm", "C1"):
        assert browser.wait_for(driver, f"return gx.rendered('plot_{q}')"), q
    before = page_curve(driver)
    assert len(before["theta"]) == 301
    # a click on a legend entry (drawn by a stand-in glyph) hides its curve, a second shows it
    assert driver.execute_async_script(LEGEND_CLICKS) == [False, True]

    # --- uploading the example series overlays it; Fit starts (its verdict is read below) -
    driver.execute_script("gx.model('tabs').active = 3")
    browser.wait_for(driver, "return gx.rendered('upload')")
    shadow_input(driver, "upload", "input[type=file]").send_keys(str(DATA))
    measured = pd.read_csv(DATA, comment="#")  # the first line may hold the series' metadata
    browser.wait_for(driver, "return gx.model('data_C1').data.theta.length == "
                             f"{len(measured)}")
    overlay = np.array(driver.execute_script("return gx.column('data_C1', 'y')"))
    np.testing.assert_allclose(overlay, 1 - measured["S"])  # S drawn as C1 = 1 - S
    browser.wait_for(driver, "return !gx.model('fit_button').disabled")
    shadow_input(driver, "fit_button", "button").click()
    browser.wait_for(driver, "return gx.model('verdict').text.includes('fitting')")
    driver.execute_script("gx.model('tabs').active = 0")
    browser.wait_for(driver, "return gx.rendered('plot_C1')")

    # --- the beta slider: the plotted data change, and match granmix solve --------------
    browser.set_and_wait(driver, "beta", "value", math.log10(0.2))
    after = page_curve(driver)
    assert not np.allclose(after["C1"], before["C1"])
    ref = solve_csv(tmp_path, "--beta", "0.2", "--theta-max", "1e4", "--points", "300", "--log",
                    "--theta-min", "1e-3")
    for c in ("theta", "C0", "C1", "Cavg_norm"):
        np.testing.assert_allclose(after[c], ref[c], rtol=1e-13, atol=0, err_msg=c)
    # the log axes, which the page sets itself, hold the new curves (down to 1e-8 of the top)
    for q in ("C0", "Cavg_norm", "C1"):
        start, end = driver.execute_script(
            f"const r = gx.model('plot_{q}').y_range; return [r.start, r.end]")
        positive = after[q][after[q] > 0]
        assert start <= max(positive.min(), 1e-8 * positive.max()) and positive.max() <= end, q
    browser.wait_for(driver, "return window.location.search.includes('beta=0.2')")
    browser.wait_for(driver, "return gx.model('export').html.includes('--beta 0.2 ')")

    # --- the exports: the page's CSV link, its command line, and the figures -------------
    downloads = tmp_path / "downloads"
    downloads.mkdir()
    driver.execute_cdp_cmd("Browser.setDownloadBehavior",
                           {"behavior": "allow", "downloadPath": str(downloads)})
    driver.execute_script(EXPORT_LINK, "curves.csv").click()
    rows = [ln.split(",") for ln in downloaded(downloads, "curves.csv").read_text().splitlines()]
    assert rows[0] == ["curve", "theta", "C0", "C1", "S", "Cavg", "Cavg_norm"]
    current = np.array([[float(v) for v in r[1:]] for r in rows[1:] if r[0] == "current"])
    np.testing.assert_array_equal(current[:, 2], after["C1"])
    # the command the page shows (a user copies it) reproduces the plotted curves
    command = driver.execute_script(SHOWN_COMMAND)
    assert command.startswith("granmix solve --alpha 10.0 --beta 0.2 "), command
    shown = solve_csv(tmp_path, *shlex.split(command)[2:])
    for c in ("theta", "C0", "C1", "Cavg_norm"):
        np.testing.assert_array_equal(shown[c], after[c], err_msg=c)
    query = driver.execute_script("return window.location.search")
    with urllib.request.urlopen(url + "export/commands.sh" + query, timeout=60) as response:
        assert command in response.read().decode().splitlines()
    # the plots' save tool: a PNG, and an SVG once chosen (the plots are built again)
    check_png(save_figure(driver, downloads, "plot_C1", "granmix_C1.png"))
    driver.execute_script("gx.model('figure_format').value = 'svg'")
    browser.wait_for(driver, BACKEND_IS.replace("BACKEND", "svg"), timeout=60)
    check_svg(driver, save_figure(driver, downloads, "plot_C1", "granmix_C1.svg"), after)
    driver.execute_script("gx.model('figure_format').value = 'canvas'")
    browser.wait_for(driver, BACKEND_IS.replace("BACKEND", "canvas"), timeout=60)

    # --- a preset reproduces a paper figure family (Fig. 5: nu = 1, lam = 0) ------------
    from granmix import solve
    from granmix.paper.McCoy_Madras_2005.settings import FAMILIES

    driver.execute_script("gx.model('preset').value = 'fig5'")
    family = FAMILIES["fig5"]
    browser.wait_for(driver, "const f = gx.model('family_source').data;"
                             f"return f.xs.length == {len(family.curves)}", timeout=120)
    assert driver.execute_script("return gx.model('nu').value") == 1.0
    labels = driver.execute_script("return gx.model('family_source').data.label")
    assert labels == [family.label(c, tex=False) for c in family.curves]
    xs = driver.execute_script("return gx.model('family_source').data.xs.map(a => Array.from(a))")
    c1 = driver.execute_script("return gx.model('family_source').data.C1.map(a => Array.from(a))")
    for spec, x, y in zip(family.curves, xs, c1, strict=True):
        ref = solve(family.model(spec), np.array(x), method=family.method_for(spec))
        np.testing.assert_allclose(y, ref.C1, rtol=2e-6, atol=1e-14)
    # late in time C1 follows Table 1's theta^-2 (Fig. 5c), with the dashed law drawn
    law = driver.execute_script(  # the legend of the plot on the page (rebuilt by the preset)
        "const legend = gx.view('plot_C1').model.center.find((r) => r.items != null);"
        "return legend.items.find((i) => i.name == 'law_C1')"
        ".get_labels_list_from_label_prop()[0]")
    assert "θ^-2" in law
    drawn = np.array(driver.execute_script("return gx.column('main_source', 'C1_law')"),
                     dtype=float)
    assert np.isfinite(drawn).sum() > 10

    # --- the Fit button gives the verdict of granmix fit run apart -----------------------
    driver.execute_script("gx.model('tabs').active = 3")
    verdict = browser.wait_for(driver, "const v = gx.model('verdict').text; return "
                                       "(v.includes('Best fit') || v.includes('fit failed')) && v",
                               timeout=FIT_TIMEOUT)
    assert "Best fit" in verdict, verdict
    report = reference.result(timeout=FIT_TIMEOUT)
    best = report.best
    best_text = (best.label if getattr(best, "nu", None) is None
                 else f"ν = {best.nu:g}, λ = {best.lam:g}")
    assert f"Best fit: {best_text}" in verdict
    for key in ("verdict", "within_noise"):  # the fit issue's keys, where the report has them
        if key in report.to_dict(arrays=False):
            assert key.replace("_", " ") in verdict
    theta_data = np.array(driver.execute_script("return gx.column('data_C1', 'theta')"))
    tau = min(report.cases, key=report.qaic).params["tau"].value  # its ranking's best case
    np.testing.assert_allclose(theta_data, measured["t"] / tau, rtol=1e-6)

    # --- a malformed upload: the CLI's message in the page, and the app keeps working ----
    bad = tmp_path / "malformed.csv"
    bad.write_text("t,S\n0,0\n1,0.4\n2,oops\n")
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    assert cli_main(["fit", "malformed.csv"]) == 2
    message = capsys.readouterr().err.strip().split("error: ", 1)[1]
    shadow_input(driver, "upload", "input[type=file]").send_keys(str(bad))
    browser.wait_for(driver, "return gx.model('error').text.length > 0")
    shown = driver.execute_script("const d = document.createElement('div');"
                                  "d.innerHTML = gx.model('error').text; return d.textContent")
    assert shown == f"error: {message}"
    driver.execute_script("gx.model('tabs').active = 0")
    browser.set_and_wait(driver, "beta", "value", math.log10(0.1))
    again = page_curve(driver)
    ref = solve_csv(tmp_path, "--nu", "1", "--beta", "0.1", "--theta-max", "1e5", "--points", "300",
                    "--log", "--theta-min", "1e-4", "--method", "moments", "--rtol", "1e-08")
    np.testing.assert_allclose(again["C1"], ref["C1"], rtol=1e-13)
    assert driver.execute_script("return gx.model('error').text") == ""

    # --- the address holds the view: opening it again shows the same curves -------------
    browser.wait_for(driver, "return window.location.search.includes('beta=0.1')")
    link = driver.execute_script("return window.location.href")
    assert "preset=fig5" in link and "nu=1.0" in link
    browser.install_helpers(driver, link, timeout=60)
    browser.wait_for(driver, f"return gx.model('family_source').data.xs.length == "
                             f"{len(family.curves)}")
    np.testing.assert_array_equal(page_curve(driver)["C1"], again["C1"])
    assert driver.execute_script("return gx.model('preset').value") == "fig5"

    time.sleep(0.5)
    shot = tmp_path / "explore.png"
    driver.save_screenshot(str(shot))
    assert shot.stat().st_size > 10_000
