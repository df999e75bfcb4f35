"""The time-series driver and ``granmix particles``: synthetic mixing, real drum snapshots,
outputs, bad input, and the hand-off to ``granmix fit``."""

from __future__ import annotations

import gzip
import importlib.util
import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from test_particles_readers import DATA, dump_text

from granmix.cli import main
from granmix.errors import GranmixError
from granmix.particles import COLUMNS, analyze_particles, analyze_snapshot, run_particles
from granmix.particles.noise import DEFAULT_RELABELS, baseline_share, sigma_columns
from granmix.particles.readers import Snapshot
from granmix.particles.series import METADATA_PREFIX

N_SIDE, LUMP = 16, 8          # 16^3 lattice sites, tracer lump of 8^3 = 512 sites
KEEP = (1.0, 0.8, 0.5, 0.25, 0.0)   # fraction of the lump still in place, per snapshot


def lattice_sites():
    g = np.stack(np.meshgrid(*[np.arange(N_SIDE)] * 3, indexing="ij"), -1).reshape(-1, 3)
    return g + 0.5, g


def mixing_snapshots(seed=0):
    """Snapshots of a periodic cubic lattice in which a tracer lump is progressively
    dispersed: a fraction KEEP[k] of the lump stays, the rest sits at random bulk sites."""
    rng = np.random.default_rng(seed)
    pos, g = lattice_sites()
    lump = np.flatnonzero(np.all(g < LUMP, axis=1))
    others = np.setdiff1d(np.arange(len(pos)), lump)
    out = []
    for k, keep in enumerate(KEEP):
        n_keep = int(round(keep * lump.size))
        types = np.ones(len(pos), dtype=int)
        stay = rng.choice(lump, n_keep, replace=False)
        pool = others if keep > 0 else np.arange(len(pos))
        moved = rng.choice(np.setdiff1d(pool, stay), lump.size - n_keep, replace=False)
        types[stay] = 2
        types[moved] = 2
        out.append(((k + 1) * 1000, pos, types))
    return out


def write_series(folder: Path, order=(3, 0, 4, 1, 2), gz_multi=True):
    """Dump files of :func:`mixing_snapshots`, written out of order, two of them in one .gz."""
    snaps = mixing_snapshots()
    box = ((0, N_SIDE),) * 3
    texts = {k: dump_text(st, p, t, 0.5, box=box, flags="pp pp pp")
             for k, (st, p, t) in enumerate(snaps)}
    order = list(order)
    if gz_multi:
        a, b = order[:2]
        (folder / "multi.dump.gz").write_bytes(gzip.compress((texts[a] + texts[b]).encode()))
        order = order[2:]
    for k in order:
        (folder / f"dump{k}.txt").write_text(texts[k])
    return snaps


@pytest.fixture(scope="module")
def series(tmp_path_factory):
    folder = tmp_path_factory.mktemp("series")
    write_series(folder)
    return analyze_particles([folder], 2, dt=1e-4, relabels=20, seed=1, cell=4.0,
                             progress=False)


def test_table_columns_order_and_time(series):
    tab = series.table
    assert list(tab.columns) == list(COLUMNS)
    np.testing.assert_array_equal(tab["step"], [1000, 2000, 3000, 4000, 5000])
    np.testing.assert_allclose(tab["t"], [0, 0.1, 0.2, 0.3, 0.4])
    assert (tab["n_tracer"] == LUMP**3).all() and (tab["n_particles"] == N_SIDE**3).all()
    assert not tab.isna().any().any()


def test_initial_lump_and_normalisations(series):
    tab = series.table
    first = tab.iloc[0]
    assert (first["n_clusters"], first["frac_single"], first["largest_cluster"]) == (1, 0, 512)
    assert first["mean_cluster_size"] == 512 and first["S"] == 0 and first["intensity"] == 1
    assert first["scale"] == 1 and first["scale_excess"] == 1
    np.testing.assert_allclose(tab["S"], tab["frac_single"] / tab["frac_single_random"])
    np.testing.assert_allclose(tab["intensity"], 1 - tab["S"])
    np.testing.assert_allclose(tab["frac_in_clusters"], 1 - tab["frac_single"])
    np.testing.assert_allclose(tab["scale"], tab["mean_cluster_size"] / 512)
    np.testing.assert_allclose(tab["clusters"], tab["n_clusters"] / 512)


def test_mixing_progresses_and_ends_random(series):
    tab = series.table
    assert np.all(np.diff(tab["S"]) > 0)
    assert np.all(np.diff(tab["largest_cluster"]) < 0)
    # cells of 4 sites: the 8^3 lump fills 8 cells exactly, fully segregated
    assert tab["lacey"].iloc[0] == pytest.approx(0, abs=1e-12)
    assert tab["danckwerts"].iloc[0] == pytest.approx(1)
    assert np.all(np.diff(tab["lacey"]) > 0)
    assert abs(tab["lacey"].iloc[-1] - 1) < 0.1 and tab["danckwerts"].iloc[-1] < 0.05
    last = tab.iloc[-1]
    # the last snapshot is itself a random mixture: S ~ 1 and no excess cluster size
    assert abs(last["S"] - 1) < 0.2
    assert abs(last["scale_excess"]) < 0.02
    # random baseline of a simple cubic lattice at p = 1/8: frac_single ~ (7/8)^6
    np.testing.assert_allclose(tab["frac_single_random"], (7 / 8) ** 6, atol=0.03)


def test_size_distribution(series):
    ds = series.distribution
    size = ds["size"].to_numpy()
    mass = (ds["cluster_count"] * ds["size"]).sum("size").to_numpy()
    np.testing.assert_array_equal(mass, series.table["n_tracer"])
    np.testing.assert_allclose((ds["cluster_count_random"] * ds["size"]).sum("size"), 512)
    np.testing.assert_array_equal(ds["cluster_count"].sel(size=1), series.table["frac_single"]
                                  * 512)
    assert size[0] == 1 and 512 in size
    assert int(ds["cluster_count"].sel(size=512)[0]) == 1


def test_results_do_not_depend_on_file_order(tmp_path, series):
    write_series(tmp_path, order=(0, 1, 2, 3, 4), gz_multi=False)
    again = analyze_particles([str(tmp_path / "dump*.txt")], [2], dt=1e-4, relabels=20,
                              seed=1, cell=4.0, progress=False)
    np.testing.assert_allclose(again.table.to_numpy(float), series.table.to_numpy(float))


def test_cli_outputs_and_fit_handoff(tmp_path, capsys):
    write_series(tmp_path)
    out, nc, fig = tmp_path / "series.csv", tmp_path / "sizes.nc", tmp_path / "fig.png"
    rc = main(["particles", str(tmp_path / "multi.dump.gz"), str(tmp_path / "dump*.txt"),
               "-T", "2", "--dt", "1e-4", "-R", "3", "-o", str(out), "--netcdf", str(nc),
               "--figure", str(fig), "--no-progress"])
    assert rc == 0
    head = out.read_text().splitlines()
    assert head[0].startswith(METADATA_PREFIX) and head[1] == ",".join(COLUMNS)
    meta = json.loads(head[0][len(METADATA_PREFIX):])
    assert meta["n_tracer"] == meta["lump_size"] == LUMP ** 3
    assert meta["dt"] == 1e-4 and meta["relabels"] == 3
    assert fig.stat().st_size > 10_000
    import xarray as xr

    with xr.open_dataset(nc, engine="scipy") as ds:
        assert ds["cluster_count"].shape[0] == 5
        np.testing.assert_allclose(ds["t"], [0, 0.1, 0.2, 0.3, 0.4])
    # granmix fit reads the CSV directly
    from granmix.fit.data import read_series

    measured = read_series(out, "S,scale")
    assert len(measured.t) == 5
    assert measured.has_sigma and measured.metadata["lump_size"] == LUMP ** 3
    # fit needs no other option: c00 and the onset default come from the metadata
    rc = main(["fit", str(out), "--cases", "0:1", "--quiet", "--json",
               str(tmp_path / "fit.json")])
    doc = json.loads((tmp_path / "fit.json").read_text())
    assert rc == 0 and doc["cases"][0]["fixed"]["c00"] == 1 / LUMP ** 3
    assert "t0" in doc["cases"][0]["params"]          # the onset is fitted by default
    assert "delayed" in doc["baseline"]
    # without --dt, t is in timesteps (and the user is told)
    rc = main(["particles", str(tmp_path / "dump*.txt"), "-T", "2", "--no-progress"])
    captured = capsys.readouterr()
    assert rc == 0 and "t is in timesteps" in captured.err
    lines = captured.out.splitlines()
    assert lines[1].startswith("step,t,") and lines[3].split(",")[1] == "1000"
    assert json.loads(lines[0][len(METADATA_PREFIX):])["time_unit"] == "timestep"


def _cli_error(capsys, args, out: Path):
    rc = main(["particles", *map(str, args), "-o", str(out), "--netcdf",
               str(out.with_suffix(".nc")), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("granmix particles: error: ")
    assert not out.with_suffix(".nc").exists()
    return err


def test_cli_bad_input_writes_nothing(tmp_path, capsys):
    write_series(tmp_path, gz_multi=False)
    out = tmp_path / "series.csv"
    out.write_text("previous\n")
    bad = tmp_path / "dump2.txt"
    text = bad.read_text().split("\n")
    row = text[20].split(" ")
    row[2] = "nan"
    bad.write_text("\n".join(text[:20] + [" ".join(row)] + text[21:]))
    err = _cli_error(capsys, [tmp_path / "dump*.txt", "-T", "2"], out)
    assert f"{bad}:21: column 'x' is NaN" in err
    assert out.read_text() == "previous\n"                    # left as it was
    bad.write_text("\n".join(text[:30]))
    err = _cli_error(capsys, [tmp_path / "dump*.txt", "-T", "2"], out)
    assert f"{bad}:31: truncated snapshot at step 3000" in err
    bad.write_text("\n".join(text).replace(" radius", " rad"))
    err = _cli_error(capsys, [tmp_path / "dump*.txt", "-T", "2"], out)
    assert f"{bad}:9: missing column 'radius'" in err
    bad.write_text("\n".join(text))
    err = _cli_error(capsys, [tmp_path / "dump*.txt", "-T", "7"], out)
    assert "dump0.txt:1: no particle of tracer type 7 in the snapshot at step 1000" in err
    err = _cli_error(capsys, [tmp_path / "dump*.txt", "-T", "1,2"], out)
    assert "every particle" in err
    err = _cli_error(capsys, [tmp_path / "dump*.txt", "-T", "two"], out)
    assert "--tracer-type" in err
    shutil.copy(tmp_path / "dump1.txt", tmp_path / "dump9.txt")
    err = _cli_error(capsys, [tmp_path / "dump*.txt", "-T", "2"], out)
    assert "dump9.txt:1: step 2000 appears twice (also in " in err and "dump1.txt:1)" in err
    err = _cli_error(capsys, [tmp_path / "dump4.txt", "-T", "2", "--dt", "-1"], out)
    assert "dt must be > 0" in err
    assert out.read_text() == "previous\n"


def test_refuses_an_already_mixed_first_snapshot(tmp_path):
    write_series(tmp_path, gz_multi=False)
    with pytest.raises(GranmixError, match="no more clustered than a random mixture"):
        analyze_particles([tmp_path / "dump4.txt"], 2, progress=False)


def test_table_input_with_t_column(tmp_path):
    rows = []
    for k, (_, pos, types) in enumerate(mixing_snapshots()[:3]):
        for i in range(len(pos)):
            rows.append(f"{0.5 * k},{i},{types[i]},{pos[i, 0]},{pos[i, 1]},{pos[i, 2]},1.0")
    (tmp_path / "table.csv").write_text("t,id,type,x,y,z,diameter\n" + "\n".join(rows) + "\n")
    s = analyze_particles([tmp_path / "table.csv"], 2, progress=False)
    np.testing.assert_array_equal(s.table["step"], [0, 1, 2])
    np.testing.assert_allclose(s.table["t"], [0, 0.5, 1.0])
    assert s.table["n_clusters"].iloc[0] == 1
    with pytest.raises(GranmixError, match="--dt applies to steps"):
        analyze_particles([tmp_path / "table.csv"], 2, dt=0.1, progress=False)
    write_series(tmp_path, gz_multi=False)
    with pytest.raises(GranmixError, match="cannot be combined with snapshots that have no"):
        analyze_particles([tmp_path / "table.csv", tmp_path / "dump0.txt"], 2, progress=False)


def test_real_drum_snapshots():
    """LIGGGHTS drum (examples/drum): the lump is one compact cluster at first and
    disperses over the four revolutions."""
    s = run_particles([DATA / "drum.dump.gz"], 2, dt=2e-5, relabels=5, progress=False,
                      output=os.devnull)
    tab = s.table
    assert tab["n_clusters"].iloc[0] == 1 and tab["frac_single"].iloc[0] == 0
    assert tab["largest_cluster"].iloc[0] == tab["n_tracer"].iloc[0] > 50
    assert tab["S"].iloc[-1] > 0.3 and tab["scale"].iloc[-1] < 0.3
    assert tab["lacey"].iloc[-1] > tab["lacey"].iloc[0]
    assert 0.3 < tab["frac_single_random"].mean() < 0.7
    np.testing.assert_allclose(tab["t"].iloc[-1], (225000 - 25000) * 2e-5)


def _liggghts():
    spec = importlib.util.spec_from_file_location(
        "run_drum", Path(__file__).parents[1] / "examples" / "drum" / "run_drum.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_end_to_end_drum(tmp_path):
    """LIGGGHTS -> granmix particles -> granmix fit (examples/drum/run_drum.py), one
    revolution; about 30 s. It runs wherever LIGGGHTS is installed (Debian package
    ``liggghts``) and is skipped elsewhere: short enough for CI."""
    run_drum = _liggghts()
    if run_drum.find_liggghts() is None:
        pytest.skip("no LIGGGHTS executable (liggghts or lmp_*) on PATH")
    sys.modules.pop("make_drum_stl", None)
    rc = run_drum.main(["--out", str(tmp_path), "--nrev", "1", "--relabels", "3",
                        "--cases", "0:1"])
    assert rc == 0
    import pandas as pd

    tab = pd.read_csv(tmp_path / "series.csv", comment="#")
    expected = list(COLUMNS)
    expected.insert(2, "revolutions")
    assert list(tab.columns) == expected
    np.testing.assert_allclose(tab["revolutions"], tab["t"] / run_drum.PERIOD)
    assert len(tab) == 21 and tab["n_clusters"].iloc[0] >= 1
    assert tab["S"].iloc[-1] > tab["S"].iloc[0]
    doc = json.loads((tmp_path / "fit.json").read_text())
    assert doc["verdict"] and doc["data"]["metadata"]["relabels"] == 3
    assert doc["data"]["sigma_given"] and "t0" in doc["cases"][0]["params"]
    assert (tmp_path / "particles.png").stat().st_size > 0



# --- the noise columns ----------------------------------------------------------------------
def _random_configurations(k_configs, relabels, seed=5):
    """S of independent random tracer configurations on one packing, and their sigma_S."""
    import pandas as pd

    pos, _ = lattice_sites()
    rng = np.random.default_rng(seed)
    rows, spread_f, spread_m = [], [], []
    for k in range(k_configs):
        types = np.ones(len(pos), dtype=int)
        types[rng.choice(len(pos), LUMP ** 3, replace=False)] = 2
        snap = Snapshot(step=k, ids=np.arange(len(pos)), types=types, positions=pos,
                        radius=np.full(len(pos), 0.5), box_lo=np.zeros(3),
                        box_hi=np.full(3, float(N_SIDE)), periodic=np.ones(3, dtype=bool))
        row, _, rand, _, _ = analyze_snapshot(snap, [2], relabels=relabels, seed=seed + 1)
        rows.append(row)
        spread_f.append(np.array([r.frac_single for r in rand]))
        spread_m.append(np.array([r.mean_cluster_size for r in rand]))
    tab = pd.DataFrame(rows)
    tab["S"] = tab["frac_single"] / tab["frac_single_random"]
    var_f = float(np.mean([np.var(v, ddof=1) for v in spread_f]))
    var_m = float(np.mean([np.var(v, ddof=1) for v in spread_m]))
    return tab, sigma_columns(tab, var_f, var_m, relabels)


@pytest.mark.parametrize("relabels", [2, DEFAULT_RELABELS])
def test_sigma_S_matches_the_scatter_of_independent_random_configurations(relabels):
    """At full mixing sigma_S (noise.py) is the scatter of S over independent random
    configurations of the same packing: with 2 relabellings the baseline's share is
    sqrt(1/3) of it, with the default at most a third. 80 configurations: the sample SD is
    within 8 % (1 SD) of its expectation, checked to 25 %."""
    tab, sig = _random_configurations(80, relabels)
    scatter = float(np.std(tab["S"], ddof=1))
    predicted = float(np.sqrt(np.mean(sig["sigma_S"] ** 2)))
    assert abs(scatter / predicted - 1.0) < 0.25, (scatter, predicted)
    # the mean cluster size scatters like sqrt(V_m) (sigma_scale times m0, here 1)
    m_scatter = float(np.std(tab["mean_cluster_size"], ddof=1))
    m_pred = float(sig["sigma_scale"][0] * tab["mean_cluster_size"].iloc[0])
    assert abs(m_scatter / m_pred - 1.0) < 0.25, (m_scatter, m_pred)


def test_default_relabels_keep_the_baseline_below_a_third_of_sigma_S():
    assert np.all(baseline_share(np.linspace(0, 1.2, 25), DEFAULT_RELABELS) <= 1 / 3)
    assert baseline_share(1.2, DEFAULT_RELABELS - 1) > 1 / 3   # the least such R


def test_sigma_columns_period_and_folder_that_skips_other_files(tmp_path, series):
    write_series(tmp_path, gz_multi=True)
    (tmp_path / "log.liggghts").write_text("LIGGGHTS log\n")
    (tmp_path / "in.drum").write_text("units si\n")
    s = analyze_particles([tmp_path], 2, dt=1e-4, relabels=20, seed=1, cell=4.0,
                          period=0.2, progress=False)
    assert "skipped 2 file(s) that are not dump files: in.drum, log.liggghts" in s.notes[0]
    np.testing.assert_allclose(s.table["revolutions"], s.table["t"] / 0.2)
    for q in ("S", "intensity", "scale", "scale_excess"):
        sig = s.table[f"sigma_{q}"].to_numpy()
        assert np.all(np.isfinite(sig) & (sig > 0)), q
    np.testing.assert_allclose(s.table["sigma_intensity"], s.table["sigma_S"])
    assert s.metadata["relabels"] == 20 and s.metadata["period"] == 0.2
    np.testing.assert_allclose(s.table["S"], series.table["S"])
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("x\n")
    with pytest.raises(GranmixError, match="holds no dump file.*skipped notes.txt"):
        analyze_particles([tmp_path / "empty"], 2, progress=False)
    with pytest.raises(GranmixError, match="relabels must be an integer >= 2"):
        analyze_particles([tmp_path], 2, relabels=1, progress=False)


def _drum_configurations(keep, k_configs, relabels, seed=11):
    """S of independent configurations of the LIGGGHTS drum's tracers (about 80 of 540
    spheres, tests/data/drum.dump.gz) on its last packing, and their sigma_S: ``keep`` of
    them in one compact cluster (the particles nearest a random one), the rest at random."""
    import dataclasses

    import pandas as pd

    from granmix.particles.readers import read_snapshots

    snap = read_snapshots(DATA / "drum.dump.gz")[-1]
    n, n_tr = len(snap.ids), int(np.sum(snap.types == 2))
    rng = np.random.default_rng(seed)
    rows, spread_f, spread_m = [], [], []
    for k in range(k_configs):
        types = np.ones(n, dtype=int)
        near = np.argsort(np.sum((snap.positions - snap.positions[rng.integers(n)]) ** 2,
                                 axis=1))[:keep]
        types[near] = 2
        types[rng.choice(np.setdiff1d(np.arange(n), near), n_tr - keep, replace=False)] = 2
        row, _, rand, _, _ = analyze_snapshot(dataclasses.replace(snap, types=types, step=k),
                                              [2], relabels=relabels, seed=seed + 1)
        rows.append(row)
        spread_f.append(np.array([r.frac_single for r in rand]))
        spread_m.append(np.array([r.mean_cluster_size for r in rand]))
    tab = pd.DataFrame(rows)
    tab["S"] = tab["frac_single"] / tab["frac_single_random"]
    return tab, spread_f, spread_m, n_tr


def test_sigma_S_at_a_small_tracer_count_matches_random_configurations():
    """At the drum's own tracer count (82: the example series' lump) sigma_S is the scatter
    of S over independent random configurations: 60 of them, the sample SD within 9 % (1 SD)
    of its expectation, checked to 25 %."""
    tab, spread_f, spread_m, n_tr = _drum_configurations(0, 60, DEFAULT_RELABELS)
    assert n_tr < 100
    from granmix.particles.noise import pooled_variance

    sig = sigma_columns(tab, pooled_variance(spread_f), pooled_variance(spread_m),
                        DEFAULT_RELABELS)
    scatter = float(np.std(tab["S"], ddof=1))
    predicted = float(np.sqrt(np.mean(sig["sigma_S"] ** 2)))
    assert abs(scatter / predicted - 1.0) < 0.25, (scatter, predicted)


@pytest.mark.slow
def test_sigma_S_overstates_the_noise_of_a_partly_mixed_state():
    """Before full mixing sigma_S (the scatter of a random configuration) is an upper bound:
    with part of the 82 tracers still in one compact cluster, S of independent
    configurations scatters less than sigma_S says (measured: by 1.1x at S = 0.84, 1.6x at
    0.68, 2x at 0.42 and 5x at 0.16, 150 configurations each), which is why chi2/dof of a
    partly mixed DEM series falls below 1 (the fit's verdict says so)."""
    from granmix.particles.noise import pooled_variance

    _, f0, m0, _ = _drum_configurations(0, 60, DEFAULT_RELABELS)
    v_f, v_m = pooled_variance(f0), pooled_variance(m0)
    for keep, factor in ((40, 1.3), (60, 1.5), (75, 3.0)):
        tab, _, _, _ = _drum_configurations(keep, 60, DEFAULT_RELABELS, seed=20 + keep)
        sig = sigma_columns(tab, v_f, v_m, DEFAULT_RELABELS)
        scatter = float(np.std(tab["S"], ddof=1))
        predicted = float(np.sqrt(np.mean(sig["sigma_S"] ** 2)))
        assert scatter * factor < predicted, (keep, scatter, predicted)
