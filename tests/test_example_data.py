"""The shipped example data: present, described, reproducible, and usable without LIGGGHTS."""

import gzip

import numpy as np
import pandas as pd
import pytest

from granmix import example_data
from granmix.cli import main
from granmix.errors import ParameterError


def test_manifest_lists_every_shipped_file_and_nothing_else():
    root = example_data.path("curve").parent
    listed = {f for e in example_data.manifest().values() for f in e["files"]}
    on_disk = {str(p.relative_to(root)) for p in root.rglob("*")
               if p.is_file() and p.suffix not in (".py", ".pyc") and p.name != "manifest.json"}
    assert listed == on_disk
    for name, entry in example_data.manifest().items():
        assert {"kind", "files", "description", "made_by", "try"} <= set(entry), name
    total = sum(example_data.size(n) for n in example_data.names())
    assert total < 3 * 2 ** 20  # a few MB at most


def test_drum_dumps_are_gzipped_liggghts_snapshots():
    files = sorted(example_data.path("drum").glob("dump*.liggghts.gz"))
    assert len(files) >= 20
    with gzip.open(files[0], "rt") as fh:
        head = [next(fh) for _ in range(9)]
    assert head[0].startswith("ITEM: TIMESTEP") and head[8].startswith("ITEM: ATOMS id type")


def test_series_is_granmix_particles_of_the_shipped_dumps(tmp_path, monkeypatch):
    """Exactly what the manifest says: the README's particles command (the manifest's "try"
    line), rerun on the copied dumps, gives the shipped series (to the last digit)."""
    import shlex

    example_data.copy("drum", tmp_path)
    monkeypatch.chdir(tmp_path)
    readme = shlex.split(example_data.manifest()["drum"]["try"])[1:]
    assert readme in _readme_data_commands()
    args = list(readme)
    del args[args.index("--figure"):args.index("--figure") + 2]  # the figure is not compared
    out = tmp_path / "series.csv"
    rc = main([*args, "--no-progress"])
    assert rc == 0
    shipped = pd.read_csv(example_data.path("drum-series"), comment="#")
    again = pd.read_csv(out, comment="#")
    assert out.read_text().splitlines()[0] == example_data.path(
        "drum-series").read_text().splitlines()[0]  # the metadata line too
    pd.testing.assert_frame_equal(again, shipped)
    assert shipped["mean_cluster_size"].iloc[0] == 82  # the --lump-size the README uses
    assert shipped["t"].iloc[-1] == pytest.approx(4.0)


def test_curve_is_the_documented_truth_plus_the_documented_noise():
    """Regenerate curve.csv from the manifest's truth (solver + seeded log-normal noise)."""
    import granmix

    truth = example_data.manifest()["curve"]["truth"]
    data = pd.read_csv(example_data.path("curve"))
    t = data["t"].to_numpy()
    model = granmix.MixingModel(nu=truth["nu"], lam=truth["lam"], alpha=truth["alpha"],
                                beta=truth["beta"], daughters=truth["daughters"],
                                c00=truth["c00"])
    res = granmix.solve(model, t / truth["tau"])
    rng = np.random.default_rng(truth["seed"])
    intensity = (1 - res.S) * np.exp(truth["noise"] * rng.standard_normal(t.size))
    scale = res.Cavg_norm * np.exp(truth["noise"] * rng.standard_normal(t.size))
    np.testing.assert_allclose(1 - data["S"], intensity, rtol=2e-5, atol=2e-6)
    np.testing.assert_allclose(data["scale"], scale, rtol=2e-5)
    assert res.horizon is None or res.horizon > t[-1] / truth["tau"]


def test_cli_list_and_copy(tmp_path, capsys):
    assert main(["example", "list"]) == 0
    out = capsys.readouterr().out
    for name in example_data.names():
        assert name in out
    assert main(["example", "copy", "all", str(tmp_path / "d")]) == 0
    assert (tmp_path / "d" / "curve.csv").is_file()
    assert (tmp_path / "d" / "drum" / "in.drum").is_file()
    capsys.readouterr()
    assert main(["example", "copy", "curve", str(tmp_path / "d")]) == 2  # refuses to overwrite
    assert "exists" in capsys.readouterr().err
    assert main(["example", "copy", "curve", str(tmp_path / "d"), "--force"]) == 0
    assert main(["example", "copy", "nope", str(tmp_path / "e")]) == 2
    assert not (tmp_path / "e").exists()
    with pytest.raises(ParameterError, match="no example named"):
        example_data.copy("nope", tmp_path)


def test_fit_runs_on_the_shipped_curve(tmp_path, capsys, monkeypatch):
    """The README's fit command on the copied curve: exit 0, and the generating case wins."""
    example_data.copy("curve", tmp_path)
    monkeypatch.chdir(tmp_path)
    rc = main(["fit", "curve.csv", "--quantity", "S,scale", "--lump-size", "1000",
               "--cases", "0:0,1:0"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert "best: 1:0" in out.out


def _readme_data_commands():
    """The README's ``granmix ...`` lines that use the shipped example files, in order."""
    import re
    import shlex
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    text = text.replace("\\\n", " ")
    cmds = []
    for block in re.findall(r"```[a-z]*\n(.*?)```", text, flags=re.S):
        for line in block.splitlines():
            if not line.startswith("granmix ") or "&&" in line:
                continue
            if line.startswith("granmix explore"):  # a server that runs until stopped: its
                continue                             # --data is tested in the real browser
            if re.search(r"drum/|drum_series\.csv|curve\.csv|series\.csv|replicates/", line):
                cmds.append(shlex.split(line, comments=True)[1:])
    return cmds


def _expand(args, cwd):
    """The shell's part: a glob that matches files becomes them (sorted), as in sh."""
    out = []
    for a in args:
        hits = sorted(str(p.relative_to(cwd)) for p in cwd.glob(a)) if "*" in a else []
        out.extend(hits or [a])
    return out


def test_readme_names_the_shipped_files():
    cmds = _readme_data_commands()
    for command in ("particles", "fit", "compare"):
        assert any(c[0] == command for c in cmds), command


def test_replicates_are_particles_series_of_two_conditions():
    """The compare example: four series of granmix particles, two per condition, each read
    by fit with its lump and sigma_S from the file, all over 4 revolutions."""
    from granmix.fit import read_series

    files = sorted(example_data.path("drum-replicates").glob("*.csv"))
    assert [p.name for p in files] == ["cohesive_rep1.csv", "cohesive_rep2.csv",
                                       "dry_rep1.csv", "dry_rep2.csv"]
    for p in files:
        s = read_series(p)
        assert s.metadata["format"] == "granmix-particles-1" and s.metadata["time_unit"] == "s"
        assert s.metadata["period"] == 1.0 and s.has_sigma
        assert s.t[0] == 0 and s.t[-1] == pytest.approx(4.0)
        assert 50 <= s.metadata["lump_size"] <= s.metadata["n_tracer"] <= 120  # ~80 tracers


@pytest.mark.slow
def test_every_readme_command_on_the_example_data_runs(tmp_path, monkeypatch, capsys):
    """A new user without LIGGGHTS: every README command that reads data runs on the copy."""
    example_data.copy("all", tmp_path)
    monkeypatch.chdir(tmp_path)
    for args in _readme_data_commands():
        rc = main(_expand(args, tmp_path))
        err = capsys.readouterr().err
        assert rc == 0, (args, err)
