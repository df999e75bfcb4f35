"""Rebuild granmix's shipped example data (``src/granmix/example_data/``).

Usage (LIGGGHTS-PUBLIC 3.8 as ``liggghts`` on PATH, e.g. ``apt-get install liggghts``)::

    python examples/make_example_data.py                   # runs the drum (about a minute)
    python examples/make_example_data.py --drum results/drum   # reuse a finished run

It writes, and describes in ``manifest.json``:

* ``drum/dump*.liggghts.gz``: every second snapshot (0.1 s apart, 4 revolutions) of
  ``examples/drum/run_drum.py --nrev 4``, gzipped;
* ``drum_series.csv``: ``granmix particles`` on exactly those files
  (``--tracer-type 2 --dt 2e-5 -R 10 --seed 1``);
* ``curve.csv``: a synthetic measured curve, ``granmix solve`` of a known case at known times
  with documented, seeded log-normal noise (see ``CURVE`` below);
* ``replicates/NAME_repK.csv``: the ``granmix particles`` series of
  ``examples/drum/run_replicates.py --replicates 2 --nrev 4`` (two cohesive drums, two dry
  ones), for ``granmix compare``.
"""

from __future__ import annotations

import argparse
import gzip
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "src" / "granmix" / "example_data"

#: The replicate drums of ``granmix compare``'s example (run_replicates.py's default
#: conditions: cohesive = 6e4 J/m^3 and dry = 0).
REPLICATES = {"replicates": 2, "nrev": 4}

#: The synthetic curve: the truth, the times and the noise (all recorded in the manifest).
CURVE = {
    "nu": 1.0, "lam": 0.0, "alpha": 10.0, "beta": 0.05, "daughters": 2, "c00": 1e-3,
    "tau_s": 2.0,            # t = tau * theta, seconds
    "t_min_s": 0.01, "t_max_s": 400.0, "points": 40,   # geometric; theta 0.005 .. 200 (< horizon)
    "noise": 0.05,           # relative: z_obs = z exp(0.05 eps), eps ~ N(0, 1), z = 1 - S, scale
    "seed": 15,
}


def sh(cmd, cwd=None):
    print("$", " ".join(map(str, cmd)), flush=True)
    subprocess.run([str(c) for c in cmd], cwd=cwd, check=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--drum", default=None, help="a finished run_drum.py --out folder to reuse")
    ap.add_argument("--replicates", default=None,
                    help="a finished run_replicates.py --out folder to reuse")
    args = ap.parse_args(argv)
    py = sys.executable
    drum = Path(args.drum) if args.drum else ROOT / "results" / "drum"
    if args.drum is None:
        sh([py, ROOT / "examples" / "drum" / "run_drum.py", "--out", drum, "--nrev", "4",
            "--no-fit"])
    dumps = sorted((drum / "post").glob("dump*.liggghts"),
                   key=lambda p: int(p.stem.removeprefix("dump")))[::2]
    ddir = OUT / "drum"
    if ddir.exists():
        shutil.rmtree(ddir)
    ddir.mkdir(parents=True)
    for p in dumps:
        with open(p, "rb") as src, gzip.GzipFile(ddir / (p.name + ".gz"), "wb", mtime=0) as dst:
            shutil.copyfileobj(src, dst)
    shutil.copy(ROOT / "examples" / "drum" / "in.drum", ddir / "in.drum")
    sh([py, "-m", "granmix", "particles", "drum/dump*.liggghts.gz", "--tracer-type", "2",
        "--dt", "2e-5", "-R", "10", "--seed", "1", "-o", "drum_series.csv", "--no-progress"],
       cwd=OUT)

    reps = Path(args.replicates) if args.replicates else ROOT / "results" / "drum-replicates"
    if args.replicates is None:
        sh([py, ROOT / "examples" / "drum" / "run_replicates.py", "--out", reps,
            "--replicates", str(REPLICATES["replicates"]), "--nrev", str(REPLICATES["nrev"]),
            "--no-fit"])
    rdir = OUT / "replicates"
    if rdir.exists():
        shutil.rmtree(rdir)
    rdir.mkdir()
    replicate_files = []
    for series in sorted(reps.glob("*/rep*/series.csv")):
        name = f"{series.parent.parent.name}_{series.parent.name}.csv"
        shutil.copy(series, rdir / name)
        replicate_files.append("replicates/" + name)

    c = CURVE
    t = np.geomspace(c["t_min_s"], c["t_max_s"], c["points"])
    theta = ",".join(repr(float(x)) for x in t / c["tau_s"])
    solved = subprocess.run(
        [py, "-m", "granmix", "solve", "--nu", str(c["nu"]), "--lam", str(c["lam"]),
         "--alpha", str(c["alpha"]), "--beta", str(c["beta"]), "-N", str(c["daughters"]),
         "--c00", str(c["c00"]), "--theta", theta], check=True, capture_output=True, text=True)
    lines = solved.stdout.strip().splitlines()
    head = lines[0].split(",")
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    col = {h: rows[:, i] for i, h in enumerate(head)}
    rng = np.random.default_rng(c["seed"])
    intensity = (1 - col["S"]) * np.exp(c["noise"] * rng.standard_normal(t.size))
    scale = col["Cavg_norm"] * np.exp(c["noise"] * rng.standard_normal(t.size))
    with open(OUT / "curve.csv", "w") as fh:
        fh.write("t,S,scale\n")
        for ti, ii, si in zip(t, intensity, scale, strict=True):
            fh.write(f"{ti:.6g},{1 - ii:.6g},{si:.6g}\n")

    manifest = {
        "drum": {
            "kind": "DEM snapshots",
            "files": ["drum/" + p.name + ".gz" for p in dumps] + ["drum/in.drum"],
            "description": (
                f"{len(dumps)} LIGGGHTS text dumps (gzipped) of the rotating drum of "
                "examples/drum: about 540 cohesive spheres of radius 2 mm in a drum of radius "
                "30 mm turning once per second; the 82 particles of type 2 are the tracer lump. "
                "One snapshot every 0.1 s (5000 timesteps of 2e-5 s) over 4 revolutions. "
                "in.drum is the LIGGGHTS input that made them."),
            "made_by": ("python examples/drum/run_drum.py --nrev 4 (LIGGGHTS-PUBLIC 3.8, "
                        "Debian package liggghts), every second dump kept and gzipped; "
                        "python examples/make_example_data.py"),
            "try": ("granmix particles 'drum/dump*.liggghts.gz' --tracer-type 2 --dt 2e-5 "
                    "-R 10 --seed 1 -o series.csv --figure particles.png"),
        },
        "drum-series": {
            "kind": "particles series",
            "files": ["drum_series.csv"],
            "description": ("the tracer-cluster measures of the drum dumps over time "
                            "(columns of granmix particles: t [s], S, scale, clusters, "
                            "Lacey, Danckwerts, ...); the lump is 82 tracers."),
            "made_by": ("granmix particles 'drum/dump*.liggghts.gz' --tracer-type 2 --dt 2e-5 "
                        "-R 10 --seed 1 -o drum_series.csv"),
            "try": "granmix fit drum_series.csv",
        },
        "curve": {
            "kind": "synthetic measured curve",
            "files": ["curve.csv"],
            "description": (
                f"{c['points']} measurements (t [s], S, scale = C^avg/C^avg_0) of a known case: "
                f"nu = {c['nu']:g}, lam = {c['lam']:g}, alpha = {c['alpha']:g}, "
                f"beta = {c['beta']:g}, N = {c['daughters']}, C0_0 = {c['c00']:g} (a lump of "
                f"1000 particles), tau = {c['tau_s']:g} s (t = tau theta), at times "
                f"geometric from {c['t_min_s']:g} to {c['t_max_s']:g} s (theta up to 200, before "
                "the validity horizon at 353). Noise: 1 - S and scale each multiplied by "
                f"exp({c['noise']:g} eps), eps standard normal, seed {c['seed']} "
                "(numpy default_rng; 1 - S first, then scale). Values to 6 digits."),
            "made_by": ("granmix solve --nu 1 --lam 0 --alpha 10 --beta 0.05 -N 2 --c00 1e-3 "
                        "--theta <t/2>, then the noise above; python examples/"
                        "make_example_data.py"),
            "truth": {**{k: c[k] for k in ("nu", "lam", "alpha", "beta", "daughters", "c00")},
                      "tau": c["tau_s"], "noise": c["noise"], "seed": c["seed"]},
            "try": "granmix fit curve.csv --quantity S,scale --lump-size 1000 --objective log",
        },
        "drum-replicates": {
            "kind": "particles series of replicate runs",
            "files": replicate_files,
            "description": (
                "granmix particles series (as drum_series.csv) of four drums of "
                "examples/drum, 4 revolutions each, a snapshot every 0.05 s: two cohesive "
                "(cohesion energy density 6e4 J/m^3) and two dry (0), each pair differing only "
                "in the seed with which the bulk particles were inserted (32452867, "
                "32452883), so each lump holds other particles in another arrangement."),
            "made_by": (f"python examples/drum/run_replicates.py --replicates "
                        f"{REPLICATES['replicates']} --nrev {REPLICATES['nrev']} --no-fit "
                        "(LIGGGHTS-PUBLIC 3.8; granmix particles --tracer-type 2 --dt 2e-5 "
                        "--period 1 -R 12 on each); python examples/make_example_data.py"),
            "try": ("granmix compare --group cohesive replicates/cohesive_rep*.csv --group dry "
                    "replicates/dry_rep*.csv --quantity S --cases 0:0,0:1"),
        },
    }
    (OUT / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
