"""The documentation site builds with --strict; the tutorials execute.

The default test runs the fast build (tutorials converted but not executed, one paper
figure): every page, the API reference from the docstrings, the generated --help and README
sections, links checked. The slow test runs ``make docs``' full build, executing every
tutorial (a failing cell fails the build).
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytest.importorskip("mkdocs")
pytest.importorskip("mkdocs_jupyter")
pytest.importorskip("mkdocstrings")


def _build(tmp_path, **env):
    site = tmp_path / "site"
    full_env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "NO_MKDOCS_2_WARNING": "1",
                **env}
    p = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d",
                        str(site)], cwd=ROOT, capture_output=True, text=True, env=full_env)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return site


def _text(site, page):
    return (site / page / "index.html").read_text()


def test_fast_build_is_strict_clean(tmp_path):
    site = _build(tmp_path, GRANMIX_DOCS_EXECUTE="false", GRANMIX_DOCS_FAST="1")
    for page in ("getting-started", "theory", "paper", "benchmarks", "reference/physical",
                 "reference/model", "tutorials/t1_paper"):
        assert (site / page / "index.html").is_file(), page
    for cmd in ("solve", "paper", "distribution", "fit", "compare", "particles", "map",
                "example"):
        html = _text(site, f"commands/{cmd}")
        assert f"$ granmix {cmd} --help" in html, cmd  # the live --help
    assert "--physical" in _text(site, "commands/solve")
    theory = _text(site, "theory")
    for n in (1, 5, 11, 22, 28, 32, 37, 39):
        assert f"({n})" in theory or f"({n}a)" in theory, n
    assert "κ_d/κ_g" in theory and "validity horizon" in theory.lower()
    assert "solve_dimensional" in _text(site, "reference/physical")


@pytest.mark.slow
def test_full_build_executes_every_tutorial(tmp_path):
    site = _build(tmp_path)
    for name in ("t1_paper", "t2_physical", "t3_dem", "t4_beyond", "t5_map"):
        html = _text(site, f"tutorials/{name}")
        assert "Traceback" not in html, name
        assert "data:image/png;base64" in html, name  # executed: figures are embedded
    assert "identical to the serial map: True" in _text(site, "tutorials/t5_map")
    t3 = _text(site, "tutorials/t3_dem")
    assert "verdict:" in t3 and "p_same" in t3
    assert t3.count("is inside") == 3  # the known curve: the truth in each 95 % interval
    assert "IProgress" not in _text(site, "tutorials/t4_beyond")
    assert 'id="table-1-of-mccoy' not in _text(site, "paper")  # no second page title
    assert "θ^-1/2" in _text(site, "paper")
    for key in ("fig2", "fig3", "fig4", "fig5", "fig6", "fig_lam23"):
        assert (site / "paper" / f"{key}.png").is_file(), key
