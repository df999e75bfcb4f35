"""reproduce(): the files of the report, their content, and two runs giving the same numbers."""

import json
import re

import pytest

from granmix.errors import GranmixError
from granmix.paper import reproduce
from granmix.paper.McCoy_Madras_2005 import settings

SUBSET = ("fig4",)


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    # the claim checks are left out here (test_paper_claims runs them; the slow test runs
    # everything twice)
    outs = []
    for i in range(2):
        out = tmp_path_factory.mktemp(f"paper{i}")
        outs.append((out, reproduce(out, figures=SUBSET, claims=False, dpi=40,
                                    progress=False)))
    return outs


def test_files_written_and_not_empty(two_runs):
    out, summary = two_runs[0]
    names = {"table1.csv", "table1.md", "index.html", "summary.json"}
    for key in SUBSET:
        if summary["numbers"]["families"][settings.FIGURES[key].panels[0].family]["skipped"]:
            continue
        names |= {f"{key}.png", f"{key}.svg"}
    for name in names:
        assert (out / name).stat().st_size > 0, name
        if name.endswith(".svg"):
            assert b"<svg" in (out / name).read_bytes()[:2000]
    assert set(summary["files"]) == names
    assert not list(out.glob(".*"))  # no temporary files left behind


def test_summary_json(two_runs):
    out, summary = two_runs[0]
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["numbers"] == json.loads(json.dumps(summary["numbers"]))
    assert on_disk["parameters"]["base"] == dict(settings.BASE)
    assert set(on_disk["parameters"]["families"]) == set(settings.FAMILIES)
    assert {"python", "granmix", "numpy", "scipy", "matplotlib"} <= set(on_disk["versions"])
    assert {"compute", "figures", "total"} <= set(on_disk["timings_s"])
    assert on_disk["passed"]["table1"] is True
    assert on_disk["passed"]["claims"] == {}


def test_two_runs_give_identical_numbers(two_runs):
    (out1, s1), (out2, s2) = two_runs
    assert s1["numbers"] == s2["numbers"]
    assert (out1 / "table1.csv").read_bytes() == (out2 / "table1.csv").read_bytes()
    assert (out1 / "table1.md").read_bytes() == (out2 / "table1.md").read_bytes()
    for key in SUBSET:  # the figures too, byte for byte
        for ext in ("png", "svg"):
            if (out1 / f"{key}.{ext}").exists():
                assert (out1 / f"{key}.{ext}").read_bytes() == \
                    (out2 / f"{key}.{ext}").read_bytes(), f"{key}.{ext}"


def test_index_html_is_self_contained(two_runs):
    out, summary = two_runs[0]
    html = (out / "index.html").read_text()
    drawn = [k for k in SUBSET if (out / f"{k}.png").exists()]
    assert html.count("data:image/png;base64,") == len(drawn)
    # no resource loaded from elsewhere: every src= is a data: URI
    assert all(src.startswith("data:") for src in re.findall(r"src=['\"]([^'\"]+)", html))
    assert "<script" not in html and "http" not in html.split("</style>")[0]
    for where, *_ in settings.TYPOS:
        assert where in html
    assert html.count('class="pass"') >= 12  # the Table 1 cells
    assert "not checked in this run" in html
    assert "no longer describes whole particles" in html
    assert "beyond the point where clusters hold whole particles" in html


def test_bad_arguments_are_one_line_errors(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(GranmixError, match="not a directory"):
        reproduce(f, figures=("fig4",), progress=False)
    with pytest.raises(GranmixError, match="invalid figure 'fig9'"):
        reproduce(tmp_path / "o", figures=("fig9",), progress=False)
    with pytest.raises(GranmixError, match="dpi"):
        reproduce(tmp_path / "o", figures=("fig4",), dpi=0, progress=False)
    with pytest.raises(GranmixError, match="png"):
        reproduce(tmp_path / "o", figures=("fig4",), formats=("svg",), progress=False)
    assert not (tmp_path / "o").exists()  # nothing created on refused input
