"""granmix paper: help, errors with exit status 2, and (slow) the full run."""

import json

import pytest

from granmix.cli import main
from granmix.paper.McCoy_Madras_2005 import settings


def test_help_lists_every_option(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["paper", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for opt in ("--out", "--figures", "--no-checks", "--dpi", "--no-svg", "--quiet", "index.html",
                "table1.csv", "summary.json"):
        assert opt in text


@pytest.mark.parametrize("argv,msg", [
    (["--figures", "fig9"], "invalid figure 'fig9'"),
    (["--dpi", "0"], "dpi"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, argv, msg):
    assert main(["paper", "--out", str(tmp_path / "o"), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and msg in err and "Traceback" not in err


def test_out_is_a_file_exits_2(tmp_path, capsys):
    f = tmp_path / "f"
    f.write_text("")
    assert main(["paper", "--out", str(f), "--quiet"]) == 2
    assert "not a directory" in capsys.readouterr().err


@pytest.mark.slow
def test_full_run_writes_every_figure_and_repeats(tmp_path, capsys):
    from granmix.paper.McCoy_Madras_2005 import claims

    out = tmp_path / "paper"
    assert main(["paper", "--out", str(out)]) == 0
    assert "index.html" in capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    claims._transition_rows.cache_clear()
    claims._fig5_solutions.cache_clear()
    assert main(["paper", "--out", str(tmp_path / "again"), "--quiet", "--no-svg"]) == 0
    again = json.loads((tmp_path / "again" / "summary.json").read_text())
    assert again["numbers"] == summary["numbers"]
    assert len(summary["passed"]["claims"]) == len(claims.CHECKS)
    for key in settings.FIGURES:
        fam = settings.FIGURES[key].panels[0].family
        if summary["numbers"]["families"][fam]["skipped"]:
            assert key == "fig_lam23"
            continue
        for ext in ("png", "svg"):
            assert (out / f"{key}.{ext}").stat().st_size > 1000
    assert summary["passed"]["table1"] is True
    assert summary["timings_s"]["total"] > 0
