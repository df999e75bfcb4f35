"""``granmix fit`` on the command line: table, JSON keys, figure, and refusal of bad data."""

import json

import numpy as np
import pytest

from granmix.cli import main
from granmix.fit.synthetic import BASE_TIMES, BASE_TRUTH, synthetic_series


def write_series(path, case=(0.0, 1.0), quantities=("S", "scale"), noise=0.05, seed=5,
                 extra_rows=""):
    s = synthetic_series(*case, t=np.concatenate([[0.0], BASE_TIMES]), quantities=quantities,
                         noise=noise, seed=seed, **BASE_TRUTH)
    cols = ["t", *quantities, "lacey"]
    lines = [",".join(cols)]
    for i, t in enumerate(s.t):
        lines.append(",".join([repr(float(t))] + [repr(float(c.measured[i])) for c in s.channels]
                              + ["0.5"]))
    path.write_text("\n".join(lines) + "\n" + extra_rows)
    return path


def test_fit_writes_table_json_and_figure(tmp_path, capsys):
    data = write_series(tmp_path / "series.csv")
    out, fig = tmp_path / "fit.json", tmp_path / "fit.png"
    code = main(["fit", str(data), "--quantity", "S,scale", "--c00", "1e-4",
                 "--json", str(out), "--plot", str(fig)])
    assert code == 0
    text = capsys.readouterr().out
    assert "best: 0:1" in text and "exp" in text and "AIC" in text and "verdict: " in text
    d = json.loads(out.read_text())
    assert {"best", "indistinguishable", "cases", "baseline"} <= set(d)
    assert d["best"] == {"nu": 0.0, "lam": 1.0, "label": "0:1", "model": "moments"}
    assert isinstance(d["indistinguishable"], list)
    assert [(c["nu"], c["lam"]) for c in d["cases"]] == [(0, 0), (0, 1), (1, 0), (1, 1)]
    for c in d["cases"]:
        assert {"nu", "lam", "aic", "bic", "rss", "n_points", "params", "fixed"} <= set(c)
        assert set(c["params"]) == {"tau", "alpha", "beta_eff"}
        for p in c["params"].values():
            assert set(p) == {"value", "stderr", "ci95", "identified"}
        assert c["fixed"]["c00"] == 1e-4
        assert c["n_points"] == 2 * len(BASE_TIMES) + 2
    best = next(c for c in d["cases"] if (c["nu"], c["lam"]) == (0, 1))
    assert best["params"]["tau"]["value"] == pytest.approx(2.0, rel=0.05)
    assert {"aic", "bic", "rss", "n_points", "params"} <= set(d["baseline"])
    assert {"M0", "k", "scale0", "k_scale"} == set(d["baseline"]["params"])
    assert fig.stat().st_size > 10_000 and fig.read_bytes()[:4] == b"\x89PNG"


def test_fit_c00_free_and_lump_size(tmp_path, capsys):
    data = write_series(tmp_path / "s.csv", case=(0.0, 0.0), noise=0.0)
    out = tmp_path / "f.json"
    code = main(["fit", str(data), "--quantity", "S,scale", "--lump-size", "1e4", "--fit-c00",
                 "--cases", "0:0,0:1", "--json", str(out)])
    assert code == 0
    text = capsys.readouterr().out
    assert "exact degeneracy" in text and "(k tau, k beta_eff, k c00)" in text
    d = json.loads(out.read_text())
    case = d["cases"][0]
    assert set(case["params"]) == {"tau", "alpha", "beta_eff", "c00"}
    assert case["params"]["c00"]["stderr"] is None  # infinite: JSON null
    assert case["degeneracy"]["identified"]["c00/tau"]["value"] == pytest.approx(5e-5, rel=1e-6)


def test_sigma_column_and_S_above_one_are_censored_not_refused(tmp_path, capsys):
    rng = np.random.default_rng(2)
    t = np.geomspace(1.0, 1e5, 60)
    S_true = 1.0 - 1.0 / (1.0 + t / 2.0)  # Eq. 28, tau = 2
    sigma = np.full(t.size, 1e-3)
    S = S_true + sigma * rng.standard_normal(t.size)  # absolute noise: S > 1 near the end
    assert np.any(S > 1.0)
    p = tmp_path / "abs.csv"
    rows = "".join(f"{a:.17g},{b:.17g},{c:.17g}\n" for a, b, c in zip(t, S, sigma, strict=True))
    p.write_text("time,S,dS\n" + rows)
    out = tmp_path / "f.json"
    code = main(["fit", str(p), "--time-column", "time", "--sigma-column", "dS",
                 "--cases", "0:1,0:0", "--json", str(out), "--objective", "log"])
    assert code == 0
    assert "censored point(s)" in capsys.readouterr().out
    d = json.loads(out.read_text())
    assert d["data"]["n_censored"] >= np.count_nonzero(S > 1.0)
    assert d["best"]["label"] == "0:1"
    tau = d["cases"][0]["params"]["tau"]
    assert abs(tau["value"] - 2.0) < 3 * tau["stderr"]
    # the default likelihood: S above 1 is an ordinary noisy point, nothing is censored
    code = main(["fit", str(p), "--time-column", "time", "--sigma-column", "dS",
                 "--cases", "0:1,0:0", "--json", str(out)])
    captured = capsys.readouterr()
    text = captured.out
    assert code == 0 and "sigma given" in text and "verdict: " in text
    assert "the paper's c00 = 0.0001 is used" in captured.err
    d = json.loads(out.read_text())
    assert d["data"]["n_censored"] == 0 and d["best"]["label"] == "0:1"
    assert d["within_noise"] is True and d["cases"][0]["p_value"] > 0.01
    tau = d["cases"][0]["params"]["tau"]
    assert tau["ci95"][0] < 2.0 < tau["ci95"][1]


@pytest.mark.parametrize("rows, match", [
    ("2000,nan,0.1,0.5\n", "NaN"),
    ("-5,0.5,0.1,0.5\n", "negative"),
    ("3000,1.5,0.1,0.5\n", "far outside"),
])
def test_bad_data_exit_2_with_one_line_and_no_output(tmp_path, capsys, rows, match):
    data = write_series(tmp_path / "bad.csv", extra_rows=rows)
    out = tmp_path / "never.json"
    code = main(["fit", str(data), "--quantity", "S,scale", "--json", str(out)])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert match in err and "Traceback" not in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_too_few_points_is_refused(tmp_path, capsys):
    p = tmp_path / "short.csv"
    p.write_text("t,S\n0,0\n1,0.5\n2,0.7\n")
    assert main(["fit", str(p)]) == 2
    assert "need more points than parameters" in capsys.readouterr().err


def test_help_explains_every_option(capsys):
    with pytest.raises(SystemExit):
        main(["fit", "--help"])
    text = capsys.readouterr().out
    for opt in ("--quantity", "--time-column", "--sigma-column", "--cases", "--c00",
                "--lump-size", "--fit-c00", "--json", "--plot", "censored"):
        assert opt in text


def test_bad_output_paths_are_refused_before_fitting(tmp_path, capsys):
    data = write_series(tmp_path / "s.csv")
    assert main(["fit", str(data), "--json", str(tmp_path / "no" / "f.json")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["fit", str(data), "--plot", str(tmp_path / "fig.xyz")]) == 2
    assert "give an extension among" in capsys.readouterr().err
