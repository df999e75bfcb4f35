"""Hypothesis strategies: valid models over 12 decades, mutated command lines and files."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from granmix.model import MixingModel


def decades(lo: float, hi: float):
    """Floats spread evenly in log10 over [10^lo, 10^hi]."""
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False).map(lambda e: 10.0 ** e)


@st.composite
def models(draw, nu=(0.0, 1.0), lam=(0.0, 1.0)):
    """Valid :class:`MixingModel` parameters over 12 decades of alpha, beta and C0_0."""
    c10 = draw(st.sampled_from([0.03, 0.5, 1.0, 2.0]))
    size = draw(decades(0.0, 12.0))  # initial cluster size C1_0/C0_0, 1 to 1e12 particles
    kernel = draw(st.sampled_from(["product", "sum", "equal"]))
    kw = dict(nu=draw(st.sampled_from(nu)), lam=draw(st.sampled_from(lam)),
              alpha=draw(decades(-6, 6)), beta=draw(decades(-6, 6)),
              daughters=draw(st.integers(2, 40)), kernel=kernel, c10=c10, c00=c10 / size)
    if kernel != "equal":
        kw["q"] = draw(decades(-1, 1))
    return MixingModel(**kw)


#: Values that break naive parsing and numerics.
NASTY_VALUES = ["0", "-1", "1e308", "-1e308", "5e-324", "1e-320", "nan", "inf", "-inf", "",
                "99999999999999999999", "1.5", "abc", "0x10", "1e50", "-0", "2", "1,2", "::",
                "=", "-", "--", "0:0", "1:0", "1e-300", "3", "10",
                # solver options (--option NAME=VALUE of map and fit)
                "nodes=3", "nodes=99", "rtol=nan", "rtol=1e-300", "error_estimate=maybe",
                "error-estimate=false", "second_moment=no", "integrator=BDF", "mode=full",
                "trajectories={d}/t.csv", "=1", "seed=-1"]

#: Paths an output option may point at ({d} is the run's directory).
NASTY_PATHS = ["{d}/out.csv", "{d}/existing.csv", "{d}/missing/out.csv", "{d}", "{d}/out.bmp",
               "{d}/existing.csv/x.csv", "{d}/out.nc", "{d}/out.png", "{d}/out.svg", "-",
               "{d}/out.json", "{d}/ro/out.csv", "/proc/version", "{d}/.", ""]


def mutate_argv(base: list[str], flags: list[str]):
    """Mutations of a valid command line ``base`` (sub-command first, then its options)."""
    value = st.sampled_from(NASTY_VALUES) | st.floats().map(repr) | st.integers().map(str)
    path = st.sampled_from(NASTY_PATHS)
    token = value | path | st.sampled_from(flags) | st.text(max_size=8)

    @st.composite
    def mutated(draw):
        argv = list(base)
        for _ in range(draw(st.integers(1, 4))):
            op = draw(st.sampled_from(["replace", "insert", "delete", "flag", "path", "dup"]))
            i = draw(st.integers(1, max(len(argv), 1)))
            if op == "replace" and len(argv) > 1:
                argv[min(i, len(argv) - 1)] = draw(value)
            elif op == "insert":
                argv.insert(i, draw(token))
            elif op == "delete" and len(argv) > 1:
                del argv[min(i, len(argv) - 1)]
            elif op == "flag":
                argv[i:i] = [draw(st.sampled_from(flags)), draw(value)]
            elif op == "path":
                argv[i:i] = [draw(st.sampled_from([f for f in flags if f in OUTPUT_FLAGS]
                                                  or ["-o"])), draw(path)]
            elif op == "dup" and len(argv) > 1:
                j = min(i, len(argv) - 1)
                argv.insert(j, argv[j])
        return argv

    return mutated()


OUTPUT_FLAGS = {"-o", "--output", "--json", "--plot", "--netcdf", "--figure", "--trajectories",
                "--out"}


def dump_text(n: int, seed: int, unmixed: bool = False) -> str:
    """A valid dump of ``n`` particles of types 1 and 2 in a 10^3 box.

    ``unmixed``: touching particles on a lattice, the tracers (type 2) in one half, so that
    they form clusters (the unmixed first snapshot of a series); else types alternate at
    random positions.
    """
    rng = np.random.default_rng(seed)
    pos = rng.random((n, 3)) * 10
    types = 1 + np.arange(n) % 2
    if unmixed:
        k = np.arange(n)
        pos = np.column_stack([k % 4, (k // 4) % 4, k // 16]).astype(float) + 1.0
        types = np.where(pos[:, 0] < 3, 2, 1)
    lines = ["ITEM: TIMESTEP", "0", "ITEM: NUMBER OF ATOMS", str(n), "ITEM: BOX BOUNDS pp ff ff",
             "0 10", "0 10", "0 10", "ITEM: ATOMS id type x y z radius"]
    lines += [f"{i + 1} {types[i]} {pos[i, 0]:.6f} {pos[i, 1]:.6f} {pos[i, 2]:.6f} 0.6"
              for i in range(n)]
    return "\n".join(lines) + "\n"


@st.composite
def mutated_text(draw, text: str):
    """A text file with lines deleted, duplicated, swapped or edited, and odd bytes."""
    lines = text.split("\n")
    for _ in range(draw(st.integers(1, 5))):
        op = draw(st.sampled_from(["del", "dup", "edit", "ws", "value", "trunc", "swap"]))
        k = draw(st.integers(0, max(len(lines) - 1, 0)))
        if not lines:
            break
        if op == "del":
            del lines[k]
        elif op == "dup":
            lines.insert(k, lines[k])
        elif op == "edit":
            lines[k] = draw(st.text(max_size=20))
        elif op == "ws":
            lines[k] = lines[k].replace(" ", draw(st.sampled_from(["\t", "  ", " \t", "\r"])))
        elif op == "value":
            words = lines[k].split(" ")
            words[draw(st.integers(0, len(words) - 1))] = draw(st.sampled_from(NASTY_VALUES))
            lines[k] = " ".join(words)
        elif op == "trunc":
            lines = lines[:k]
        elif op == "swap" and len(lines) > 1:
            j = draw(st.integers(0, len(lines) - 1))
            lines[k], lines[j] = lines[j], lines[k]
    return "\n".join(lines)


def csv_series_text(n: int = 15) -> str:
    """A clean mixing curve S(t) = 1 - exp(-t/3) as CSV."""
    t = np.linspace(0, 12, n)
    return "t,S\n" + "".join(f"{a:.6g},{1 - np.exp(-a / 3):.6g}\n" for a in t)
