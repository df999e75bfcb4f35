"""Rotating drum, end to end: LIGGGHTS -> granmix particles -> granmix fit.

Usage (from anywhere; LIGGGHTS-PUBLIC 3.8 as ``liggghts``, e.g. Debian's package, or a
LAMMPS-style ``lmp_*`` build of LIGGGHTS on PATH)::

    python examples/drum/run_drum.py --out results/drum            # about a minute
    python examples/drum/run_drum.py --out /tmp/drum --nrev 1        # quicker

It writes into ``--out``: the mesh ``drum.stl``, LIGGGHTS' dumps ``post/dump*.liggghts``
and ``log.liggghts``, then

* ``series.csv``  -- ``granmix particles post --tracer-type 2 --dt DT --period 1``:
  the tracer-cluster measures per snapshot (S, scale, Lacey, ...), their sigma_* columns
  and a metadata line (lump size, dt, relabellings);
* ``sizes.nc`` and ``particles.png`` -- size distributions and the summary figure;
* ``fit.json`` and ``fit.png`` -- ``granmix fit series.csv --quantity S,scale``: the rate
  laws of McCoy & Madras (2005) ranked against the measured curves, with the verdict on
  whether any describes them within their noise.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import make_drum_stl  # noqa: E402

#: Time step of in.drum [s]; passed to LIGGGHTS and to granmix particles --dt.
DT = 2e-5
#: Period of one drum revolution in in.drum [s]; passed to granmix particles --period.
PERIOD = 1.0


def find_liggghts() -> str | None:
    """Path of a LIGGGHTS executable on PATH (``liggghts``, else ``lmp_*``), or None."""
    exe = shutil.which("liggghts")
    if exe:
        return exe
    for d in os.environ.get("PATH", "").split(os.pathsep):
        try:
            names = sorted(os.listdir(d))
        except OSError:
            continue
        for name in names:
            p = os.path.join(d, name)
            if name.startswith("lmp_") and os.access(p, os.X_OK):
                return p
    return None


def run(cmd, cwd, log=None) -> None:
    print("$", " ".join(str(c) for c in cmd), flush=True)
    t0 = time.perf_counter()
    with open(log, "w") if log else open(os.devnull, "w") as out:
        proc = subprocess.run([str(c) for c in cmd], cwd=cwd,
                              stdout=out if log else None, stderr=subprocess.STDOUT
                              if log else None)
    if proc.returncode != 0:
        raise SystemExit(f"command failed with status {proc.returncode}: {cmd[0]}"
                         + (f" (see {log})" if log else ""))
    print(f"  ({time.perf_counter() - t0:.1f} s)", flush=True)


def nice_prefix(level: int = 10) -> list[str]:
    """The ``nice`` prefix that runs a child at niceness ``level`` (the DEM run shares the
    machine): none where this process is already that nice (``nice`` adds to the current
    niceness, and at 19 LIGGGHTS would barely run) or where ``nice`` is missing."""
    exe = shutil.which("nice")
    step = level - os.nice(0)
    return [exe, "-n", str(step)] if exe and step > 0 else []


def simulate(exe, out, *, nrev, cohesion, seed=None, relabels=12, nice=10) -> Path:
    """One drum run into ``out``: the mesh, LIGGGHTS (``nice -n nice``; ``seed``: the
    insertion seed, a prime above 10000; None keeps in.drum's) and ``granmix particles``.
    Returns the path of ``series.csv``."""
    out = Path(out).resolve()
    (out / "post").mkdir(parents=True, exist_ok=True)
    for old in (out / "post").glob("dump*.liggghts"):
        old.unlink()
    shutil.copy(HERE / "in.drum", out / "in.drum")
    (out / "drum.stl").write_text(make_drum_stl.stl_text())
    seed_var = [] if seed is None else ["-var", "seed", seed]
    run([*nice_prefix(nice), exe, "-var", "nrev", nrev, "-var", "cohesion", cohesion,
         *seed_var, "-var", "dt", DT, "-in", "in.drum"], cwd=out, log=out / "screen.txt")
    granmix = [sys.executable, "-m", "granmix"]
    run([*granmix, "particles", "post", "--tracer-type", "2", "--dt", DT,
         "--period", PERIOD, "--relabels", relabels, "-o", "series.csv",
         "--netcdf", "sizes.nc", "--figure", "particles.png", "--no-progress"], cwd=out)
    return out / "series.csv"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="results/drum", help="output folder")
    ap.add_argument("--nrev", type=float, default=4, help="drum revolutions after marking")
    ap.add_argument("--cohesion", type=float, default=6e4,
                    help="cohesion energy density [J/m^3] (sjkr)")
    ap.add_argument("--seed", type=int, default=None,
                    help="insertion seed of the bed, a prime above 10000 (default: in.drum's)")
    ap.add_argument("--relabels", type=int, default=12,
                    help="random relabellings per snapshot (granmix particles -R; 12 keeps "
                         "the baseline's share of sigma_S below a third)")
    ap.add_argument("--no-fit", action="store_true", help="stop after granmix particles")
    ap.add_argument("--cases", default=None,
                    help="candidate cases for granmix fit (default: its own, Table 1's four)")
    args = ap.parse_args(argv)
    exe = find_liggghts()
    if exe is None:
        print("no LIGGGHTS executable (liggghts or lmp_*) on PATH; on Debian/Ubuntu: "
              "apt-get install liggghts", file=sys.stderr)
        return 2
    out = Path(args.out).resolve()
    simulate(exe, out, nrev=args.nrev, cohesion=args.cohesion, seed=args.seed,
             relabels=args.relabels)
    granmix = [sys.executable, "-m", "granmix"]
    if not args.no_fit:
        # series.csv carries the metadata (lump size, dt, relabellings) and the sigma_*
        # columns: granmix fit needs no other option
        cases = ["--cases", args.cases] if args.cases else []
        run([*granmix, "fit", "series.csv", "--quantity", "S,scale", "--json", "fit.json",
             "--plot", "fit.png", *cases], cwd=out)
    print(f"results in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
