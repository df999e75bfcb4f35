"""examples/drum/run_replicates.py: replicate LIGGGHTS drums of two cohesion levels ->
granmix particles -> granmix fit (joint over replicates) -> granmix compare.

The end-to-end run is a system test (``make test-system``; skipped without LIGGGHTS): two
replicates per condition, half a revolution each.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

DRUM = Path(__file__).resolve().parents[1] / "examples" / "drum"


def _script():
    sys.path.insert(0, str(DRUM))
    spec = importlib.util.spec_from_file_location("run_replicates", DRUM / "run_replicates.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_replicate_seeds_are_distinct_primes_from_the_input_seed():
    mod = _script()
    seeds = mod.replicate_seeds(4)
    assert seeds[0] == mod.FIRST_SEED == 32452867  # in.drum's own insertion seed
    assert len(set(seeds)) == 4 and seeds == sorted(seeds)
    for s in seeds:
        assert all(s % k for k in range(2, int(s**0.5) + 1))
    assert mod.is_prime(2) and not mod.is_prime(1) and not mod.is_prime(32452869)


@pytest.mark.parametrize("argv,msg", [
    (["--replicates", "1"], "at least 2"),
    (["--condition", "a=1", "--condition", "a=2"], "distinct names"),
    (["--condition", "only=1"], "two conditions"),
])
def test_bad_options_exit_2_with_one_line(argv, msg, capsys, tmp_path):
    assert _script().main(["--out", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and msg in err


def test_a_condition_names_its_cohesion(capsys):
    mod = _script()
    assert mod.condition("dry=0") == ("dry", 0.0)
    with pytest.raises(SystemExit):
        mod.build_parser().parse_args(["--condition", "dry"])
    assert "NAME=COHESION" in capsys.readouterr().err


def test_cohesion_acts_between_particles_only():
    """The cohesive-vs-dry example compares particle cohesion alone: in.drum's hull and end
    caps (``wall/gran``) declare no cohesion model, so no particle sticks to a wall in
    either condition (examples/drum/README.md; a run with the walls given a type of their
    own with zero cohesion gave byte-identical dumps). Adding one changes the example."""
    lines = [line.split("#")[0] for line in (DRUM / "in.drum").read_text().splitlines()]
    pair = [line for line in lines if line.startswith("pair_style")]
    walls = [line for line in lines if "wall/gran" in line]
    assert len(pair) == 1 and "cohesion sjkr" in pair[0]
    assert len(walls) == 3 and not any("cohesion" in line for line in walls)


@pytest.mark.system
def test_replicates_run_fit_and_compare(tmp_path):
    mod = _script()
    if mod.run_drum.find_liggghts() is None:
        pytest.skip("no LIGGGHTS executable (liggghts or lmp_*) on PATH")
    rc = mod.main(["--out", str(tmp_path), "--nrev", "0.5", "--relabels", "3",
                   "--cases", "0:1", "--bootstrap", "50"])
    assert rc == 0
    timings = json.loads((tmp_path / "timings.json").read_text())
    assert timings["conditions"] == {"cohesive": 6e4, "dry": 0.0}
    assert len(timings["seeds"]) == 2
    assert timings["cpu_seconds"]["total"] > 0  # LIGGGHTS and granmix ran as children
    series = {name: [tmp_path / name / f"rep{k}" / "series.csv" for k in (1, 2)]
              for name in ("cohesive", "dry")}
    rows = [p.read_text().splitlines()[2:] for p in series["cohesive"]]
    assert rows[0] != rows[1]  # the replicates differ (their packings)
    fit = json.loads((tmp_path / "fit_cohesive.json").read_text())
    assert len(fit["replicates"]["series"]) == 2
    assert "replicate_sd" in fit["replicates"]["noise"]["S"]
    doc = json.loads((tmp_path / "compare.json").read_text())
    assert 0.0 <= doc["p_same"] <= 1.0
    assert doc["noise"]["source"] == "replicates"  # two series per group
    assert set(doc["ratios"]) >= {"tau", "alpha", "beta_eff"}
    assert set(doc["mixing_times"]["t50"]) == {"cohesive", "dry"}
    assert set(doc["groups"]) == {"cohesive", "dry"}
    assert (tmp_path / "compare.png").stat().st_size > 0
    assert "p_same" in (tmp_path / "compare.txt").read_text()


def test_liggghts_runs_at_niceness_10_not_more(monkeypatch):
    mod = _script()
    monkeypatch.setattr(mod.run_drum.os, "nice", lambda inc: 0)
    prefix = mod.run_drum.nice_prefix()
    assert prefix[1:] == ["-n", "10"] or prefix == []  # [] only without a nice executable
    monkeypatch.setattr(mod.run_drum.os, "nice", lambda inc: 10)
    assert mod.run_drum.nice_prefix() == []
