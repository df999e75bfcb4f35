r"""Exact stochastic simulation of the particle-resolved model (method ``"kmc"``).

A finite batch holds P tracer particles. Its state is the list of cluster sizes
:math:`i \ge 2` and the number :math:`n_f` of free tracer particles, with
:math:`n_f + \sum i = P`. With the system size :math:`\Omega = P/C^{(1)}_0`, concentrations
are counts over Ω: :math:`C^{(0)} = M/\Omega`, :math:`C^{(1)} = \sum i/\Omega` and
:math:`S = n_f/\Omega` (so :math:`S + C^{(1)} = C^{(1)}_0`, Eq. 26, holds exactly in every run).

The events and their rates (dimensionless, per cluster of i particles) are those of the
particle-resolved model, the integer-size counterpart of Eqs. 3, 4 and 9 of McCoy & Madras
(2005):

* detachment :math:`i \to (i-1) + 1` at rate :math:`i^\lambda` (a cluster of two gives two
  free particles);
* attachment :math:`i + 1 \to i + 1` at rate :math:`i^\lambda n_f/\Omega = i^\lambda S`;
* aggregation :math:`i + j \to i + j` at rate :math:`2\alpha/\Omega` per unordered pair, so
  that the mean field is :math:`dC^{(0)}/d\theta = -\alpha (C^{(0)})^2` (Eq. 9);
* breakage at rate :math:`\beta i^\nu`: the i particles go to the N parts multinomially with
  Dirichlet(q, ..., q) (product kernel, Eq. 5a) or Dirichlet(q, 1, ..., 1) (sum kernel,
  Eq. 5b) probabilities; empty parts vanish, parts of one particle are free particles, and a
  split that leaves all i particles in one part changes nothing.

The initial state (Eq. 13) is :math:`C^{(0)}_0\Omega` clusters of
:math:`C^{(1)}_0/C^{(0)}_0` particles and no free particles; both numbers must be integers.

The simulation is Gillespie's, without time-step error: exponential waiting times from the
total rate, and the event chosen in proportion to its rate. Clusters are chosen by
composition-rejection over dyadic size classes (see :mod:`granmix.solvers._kmc_numba`), so
the cost of an event does not grow with the number of clusters.

An ensemble of R runs comes from one seed: :class:`numpy.random.SeedSequence` spawns one
child per run, so run r draws the same numbers whatever the number of workers. The result
holds the ensemble means of :math:`C^{(0)}` and :math:`C^{(1)}` (hence S, and
:math:`C^{avg}` as the ratio of the mean :math:`C^{(1)}` to the mean :math:`C^{(0)}`); a run
without clusters contributes zeros to both. ``result.extra`` holds, for C0, C1, S, Cavg and
Cavg_norm, the 2.5 % and 97.5 % quantiles across runs (``_lo``, ``_hi``) and the standard
error of the mean (``_sem``; for the ratio :math:`C^{avg}` by the delta method).

Notes
-----
The mean of the stochastic system differs from the deterministic particle-resolved model
(method ``"discrete"``) by :math:`O(1/\Omega)`, since aggregation is quadratic in the cluster
number (and attachment couples a cluster to the fluctuating free-particle count); a single
run's deviation from the mean is :math:`O(\Omega^{-1/2})`. The tests check both laws.

Like the deterministic particle-resolved model, and unlike the paper's continuous Eqs. 3-4,
clusters hold whole particles: a cluster of two that loses a particle is gone, so the mean
cluster size never falls below two particles and the continuous model's validity horizon
(:math:`C^{avg} < 1`) does not apply (``result.horizon`` is None). A batch whose clusters all
dissolve stays empty (free particles do not nucleate clusters); each run's extinction time
is in ``result.trajectories``.

Random numbers: the event loop draws from xoshiro256+ (four 64-bit words per run from the
run's SeedSequence child); the gamma and binomial variates of a Dirichlet-multinomial split
come from numba's generator, seeded per run from the same child.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ParameterError
from ..io import write_trajectories
from ..metrics import scale_of_segregation
from ..model import MixingModel, check_int
from ..numerics import lazy_module
from ..rates import EQUAL, PRODUCT, Rates, initial_cluster_size
from ..result import SUCCESS, MixingResult, cf_attributes
from .base import Option, Solver

if TYPE_CHECKING:  # the import graph (import-linter) sees it; it is loaded on first use
    from . import _kmc_numba  # noqa: F401 - an edge of the import graph only
#: The compiled event loop (numba): imported by the first simulation, not by reading options.
K = lazy_module("granmix.solvers._kmc_numba")

#: Largest system the solver accepts (the size array holds up to P/2 clusters).
MAX_PARTICLES = 10**8
#: Events per call of the compiled kernel between progress updates.
SEGMENT_EVENTS = 1 << 22
#: Quantiles of the band columns ``_lo`` and ``_hi``.
BAND = (0.025, 0.975)
#: The quantities with ensemble columns, in output order.
ENSEMBLE_QUANTITIES = ("C0", "C1", "S", "Cavg", "Cavg_norm")


@dataclass(frozen=True)
class System:
    r"""A finite batch of the particle-resolved model: its size and initial state.

    Attributes
    ----------
    particles : int
        P, the tracer particles.
    omega : float
        :math:`\Omega = P/C^{(1)}_0`, the system size: concentrations are counts / Ω.
    clusters : int
        :math:`C^{(0)}_0\Omega`, the initial clusters.
    cluster_size : int
        :math:`C^{(1)}_0/C^{(0)}_0`, the particles of each initial cluster (Eq. 13).
    """

    particles: int
    omega: float
    clusters: int
    cluster_size: int

    @classmethod
    def of(cls, model: MixingModel, particles) -> System:
        """The batch of ``particles`` tracer particles of ``model``; refuses non-integers."""
        P = check_int("particles", particles, minimum=2)
        if P > MAX_PARTICLES:
            raise ParameterError(f"particles must be <= {MAX_PARTICLES:.0e}, got {P}")
        size = initial_cluster_size(model, "kmc")
        if P % size:
            raise ParameterError(
                f"kmc: C0_0 Omega = {P / size:.10g} initial clusters is not an integer; "
                f"choose particles as a multiple of the initial cluster size {size}")
        return cls(particles=P, omega=P / model.c10, clusters=P // size, cluster_size=size)


@dataclass(frozen=True)
class SimulationSpec:
    """Everything the compiled event loop needs about a model and a batch (picklable).

    Attributes
    ----------
    system : System
        The batch: P, Ω and the initial clusters.
    rates : Rates
        The model's rate record (:mod:`granmix.rates`): the one definition of the four
        processes, switches applied.
    split_family : int
        How a break splits its particles (``_kmc_numba.FAM_*``): the kernel family of the
        record, with random binary breakage (product, N = 2, q = 1) as its own fast case.
    diagnostics : bool
        Integrate each channel's exact rate along the path (slower).
    """

    system: System
    rates: Rates
    split_family: int
    diagnostics: bool

    @classmethod
    def of(cls, model: MixingModel, system: System, diagnostics: bool = False) -> SimulationSpec:
        r = model.rates()
        if r.family == EQUAL:
            family = K.FAM_EQUAL
        elif r.family == PRODUCT:
            family = K.FAM_RANDOM_BINARY if (r.daughters == 2 and r.q == 1.0) else K.FAM_PRODUCT
        else:
            family = K.FAM_SUM
        return cls(system=system, rates=r, split_family=family, diagnostics=bool(diagnostics))

    # the record's fields under the names of the compiled kernels' arguments
    lam = property(lambda self: self.rates.lam)
    nu = property(lambda self: self.rates.nu)
    det_on = property(lambda self: self.rates.detachment)
    att_on = property(lambda self: self.rates.attachment)
    alpha = property(lambda self: self.rates.alpha)
    beta = property(lambda self: self.rates.beta)
    n_parts = property(lambda self: int(self.rates.daughters))
    family = property(lambda self: self.split_family)
    #: kernel shape as the splits use it (unused, and 1, for equal fragments)
    q = property(lambda self: 1.0 if self.split_family == K.FAM_EQUAL else self.rates.q)

    @property
    def n_classes(self) -> int:
        """Dyadic size classes: one when no rate depends on the size."""
        if self.lam == 0.0 and self.nu == 0.0:
            return 1
        return int(self.system.particles).bit_length() - 1

    def tables(self):
        """Power tables i^λ, i^ν and the class bounds (2^{c+2} - 1)^λ, (2^{c+2} - 1)^ν.

        i^λ and i^ν are the size factors of :func:`~granmix.rates.detachment_rate`,
        :func:`~granmix.rates.attachment_rate` and :func:`~granmix.rates.breakage_rate`;
        the loop multiplies them by the record's switches and rate constants.
        """
        n = min(K.TABLE_SIZE, self.system.particles + 1)
        sizes = np.arange(n, dtype=float)
        top = (2.0 ** (np.arange(self.n_classes) + 2) - 1.0)
        return (sizes ** self.lam, sizes ** self.nu, top ** self.lam, top ** self.nu)


#: The former name of :class:`SimulationSpec` (it is not the fragmentation kernel Ω).
KernelSpec = SimulationSpec


class Run:
    """One stochastic run: its state, advanced through the θ grid by the compiled kernel."""

    def __init__(self, spec: SimulationSpec, theta: np.ndarray, seed):
        self.spec = spec
        self.theta = theta
        sys_ = spec.system
        self.sz = np.full(max(2 * sys_.clusters, 64), sys_.cluster_size, dtype=np.int64)
        n_classes = spec.n_classes
        c0 = int(K.size_class(sys_.cluster_size, n_classes))
        self.start = np.zeros(n_classes + 1, dtype=np.int64)
        self.start[c0 + 1:] = sys_.clusters
        self.istate = np.zeros(K.N_ISTATE, dtype=np.int64)
        self.istate[K.I_PARTICLES] = sys_.particles
        self.fstate = np.zeros(K.N_FSTATE)
        self.clusters = np.zeros(theta.size, dtype=np.int64)
        self.free = np.zeros(theta.size, dtype=np.int64)
        self.k = 0
        self.tables = spec.tables()
        words = np.asarray(seed, dtype=np.uint64)
        self.rng = words[:4].copy()
        s = spec
        K.begin(self.sz, self.start, self.istate, self.fstate, sys_.omega, s.rates,
                self.tables[2], self.tables[3], self.rng,
                int(words[4] & np.uint64(0xFFFFFFFF)), s.diagnostics)

    @property
    def done(self) -> bool:
        return self.k >= self.theta.size

    def advance(self, max_events: int = SEGMENT_EVENTS) -> None:
        """Perform at most ``max_events`` events (fewer if the grid ends first)."""
        s = self.spec
        pow_lam, pow_nu, w_lam, w_nu = self.tables
        if self.start[-1] + s.n_parts > self.sz.size:
            self.sz = K.grow(self.sz, int(self.start[-1]) + s.n_parts)
        self.k = K.advance(
            self.sz, self.start, self.istate, self.fstate, self.theta, self.k,
            self.clusters, self.free, int(max_events), s.system.omega, s.rates,
            s.split_family, s.q, pow_lam, pow_nu, w_lam, w_nu, self.rng, s.diagnostics)

    def sizes(self) -> np.ndarray:
        """The current cluster sizes (a copy)."""
        return self.sz[:self.start[-1]].copy()

    def counters(self) -> np.ndarray:
        """Event counts, extinction time and compensators of this run, as one float row."""
        i, f = self.istate, self.fstate
        return np.array([i[K.I_DET], i[K.I_ATT], i[K.I_AGG], i[K.I_BRK], i[K.I_BRK_NULL],
                         i[K.I_REJ], f[K.F_EXT], f[K.F_LDET], f[K.F_LATT], f[K.F_LAGG],
                         f[K.F_LBRK]], dtype=float)


#: Names of the columns of :meth:`Run.counters`.
RUN_COUNTERS = ("detachment", "attachment", "aggregation", "breakage", "breakage_unchanged",
                "rejected", "extinction_time", "compensator_detachment",
                "compensator_attachment", "compensator_aggregation", "compensator_breakage")


def simulate(spec: SimulationSpec, theta: np.ndarray, seed, on_progress=None):
    """Simulate one run on the grid ``theta``.

    Returns the cluster numbers M and free particles n_f at each θ and the run's counters
    (:data:`RUN_COUNTERS`). ``on_progress(fraction_of_grid_done)`` is called between
    segments of :data:`SEGMENT_EVENTS` events.
    """
    run = Run(spec, theta, seed)
    done = 0.0
    while not run.done:
        run.advance()
        if on_progress is not None:
            frac = run.k / theta.size
            on_progress(frac - done)
            done = frac
    return run.clusters, run.free, run.counters()


def _simulate_batch(spec: SimulationSpec, theta: np.ndarray, seeds):
    """Worker task: several runs, stacked (top level so that worker processes can import it)."""
    out = [simulate(spec, theta, s) for s in seeds]
    return tuple(np.stack(x) for x in zip(*out, strict=True))


def run_seeds(seed, runs: int) -> tuple[int, list[np.ndarray]]:
    """The entropy of the ensemble and the seed words of each run (SeedSequence.spawn).

    Run r gets five 64-bit words from the r-th child: four for the xoshiro256+ state of the
    event loop and one (its low 32 bits) for numba's generator of the splits.
    """
    root = np.random.SeedSequence(seed)
    return root.entropy, [c.generate_state(5, dtype=np.uint64) for c in root.spawn(runs)]


def simulate_ensemble(spec: SimulationSpec, theta: np.ndarray, seeds: list[int], workers: int,
                      progress: bool | None = None):
    """Run all seeds, in this process or spread over ``workers`` processes.

    Returns arrays (runs, theta) of cluster numbers and free particles and (runs, counters).
    The rows are in seed order, so the result does not depend on ``workers``.
    """
    from tqdm.auto import tqdm

    runs = len(seeds)
    disable = None if progress in (None, True) else True

    def make_bar():
        return tqdm(total=runs, unit="run", desc="kmc", disable=disable, leave=False,
                    bar_format="{l_bar}{bar}| {n:.1f}/{total_fmt} runs "
                               "[{elapsed}<{remaining}]")

    if workers > 1 and runs > 1:
        return _pool(spec, theta, seeds, workers, make_bar)
    bar = make_bar()
    try:
        rows = [simulate(spec, theta, s, on_progress=bar.update) for s in seeds]
    finally:
        bar.close()
    return tuple(np.stack(x) for x in zip(*rows, strict=True))


def _pool(spec, theta, seeds, workers, make_bar):
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    runs = len(seeds)
    n_chunks = min(runs, 4 * workers)
    bounds = np.linspace(0, runs, n_chunks + 1).astype(int)
    clusters = np.zeros((runs, theta.size), dtype=np.int64)
    free = np.zeros((runs, theta.size), dtype=np.int64)
    counters = np.zeros((runs, len(RUN_COUNTERS)))
    # fork reuses this process's compiled kernels (no import in each worker); Python 3.12+
    # deprecates forking a process that has threads, so there the workers are spawned.
    # With fork, the workers start at the first submit, before the progress bar (and its
    # monitor thread) exists.
    method = "fork" if sys.version_info < (3, 12) and os.name == "posix" else "spawn"
    ctx = multiprocessing.get_context(method)
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as ex:
        futures = {ex.submit(_simulate_batch, spec, theta, seeds[a:b]): (a, b)
                   for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a}
        bar = make_bar()
        try:
            for fut in as_completed(futures):
                a, b = futures[fut]
                clusters[a:b], free[a:b], counters[a:b] = fut.result()
                bar.update(b - a)
        finally:
            bar.close()
    return clusters, free, counters


def ensemble_columns(clusters: np.ndarray, mass: np.ndarray, omega: float, c10: float,
                     cavg0: float):
    r"""Means, bands and standard errors of an ensemble of runs.

    ``clusters`` and ``mass`` are the integer counts M and :math:`\sum i` of each run at
    each θ, arrays (runs, theta); the concentrations are counts / Ω. Returns
    ``(C0_mean, C1_mean, extra)``. ``extra`` has ``Q_lo``, ``Q_hi`` (quantiles :data:`BAND`
    across runs) for Q in :data:`ENSEMBLE_QUANTITIES`, and ``Q_sem`` when there are at least
    two runs. The mean :math:`C^{avg}` is :math:`\bar C^{(1)}/\bar C^{(0)}`, whose standard
    error is the delta method's

    .. math::

       \mathrm{sem}^2 = \frac{\mathrm{Var}\,C^{(1)} - 2C^{avg}\,\mathrm{Cov}(C^{(0)},C^{(1)})
       + (C^{avg})^2\,\mathrm{Var}\,C^{(0)}}{R\,(\bar C^{(0)})^2} .

    Sums and deviations are taken on the counts, so rows where every run agrees (θ = 0)
    come out exact, with a standard error of exactly 0.
    """
    R = clusters.shape[0]
    n0 = clusters.sum(axis=0)
    n1 = mass.sum(axis=0)
    m0 = n0 / (R * omega)
    m1 = n1 / (R * omega)
    cavg_runs = scale_of_segregation(clusters, mass)
    per_run = {"C0": clusters, "C1": mass, "S": -mass, "Cavg": cavg_runs,
               "Cavg_norm": cavg_runs}
    scale = {"C0": 1 / omega, "C1": 1 / omega, "S": 1 / omega, "Cavg": 1.0,
             "Cavg_norm": 1 / cavg0}
    offset = {"S": c10}
    extra: dict[str, np.ndarray] = {}
    sem = {}
    if R >= 2:
        d0 = clusters - n0 / R
        d1 = mass - n1 / R
        v0 = (d0 * d0).sum(axis=0) / (R - 1)
        v1 = (d1 * d1).sum(axis=0) / (R - 1)
        cov = (d0 * d1).sum(axis=0) / (R - 1)
        ratio = scale_of_segregation(n0, n1)
        num = np.maximum(v1 - 2 * ratio * cov + ratio ** 2 * v0, 0.0)
        var_ratio = np.zeros(n0.shape)
        np.divide(num * R, n0.astype(float) ** 2, out=var_ratio, where=n0 > 0)
        sem = {"C0": np.sqrt(v0 / R) / omega, "C1": np.sqrt(v1 / R) / omega,
               "S": np.sqrt(v1 / R) / omega, "Cavg": np.sqrt(var_ratio),
               "Cavg_norm": np.sqrt(var_ratio) / cavg0}
    for q in ENSEMBLE_QUANTITIES:
        lo, hi = np.quantile(per_run[q], BAND, axis=0)
        if q == "S":  # S = C1_0 - C1: its quantiles are those of -mass, shifted
            lo, hi = lo * scale[q] + offset[q], hi * scale[q] + offset[q]
        else:
            lo, hi = lo * scale[q], hi * scale[q]
        extra[f"{q}_lo"] = lo
        extra[f"{q}_hi"] = hi
        if sem:
            extra[f"{q}_sem"] = sem[q]
    return m0, m1, extra


def trajectories_dataset(theta, C0_runs, C1_runs, counters, model: MixingModel):
    """Each run's trajectory as an :class:`xarray.Dataset` with dims (run, theta)."""
    import xarray as xr

    cavg = scale_of_segregation(C0_runs, C1_runs)
    dims = ("run", "theta")
    ds = xr.Dataset(
        {"C0": (dims, C0_runs), "C1": (dims, C1_runs), "S": (dims, model.c10 - C1_runs),
         "Cavg": (dims, cavg), "Cavg_norm": (dims, cavg / model.cavg0),
         "extinction_time": ("run", counters[:, RUN_COUNTERS.index("extinction_time")])},
        coords={"run": np.arange(counters.shape[0]), "theta": theta})
    for j, name in enumerate(RUN_COUNTERS[:6]):
        ds[f"events_{name}"] = ("run", counters[:, j].astype(np.int64))
    ds["extinction_time"].attrs["description"] = (
        "theta at which the run's last cluster vanished (inf: still clusters at the end)")
    return cf_attributes(ds)


class KMCSolver(Solver):
    """Exact stochastic simulation of P tracer particles; ensemble means and bands.

    Options
    -------
    particles : int
        P, tracer particles of the batch; Ω = P/C1_0. Must be a multiple of C1_0/C0_0.
    runs : int
        R, independent runs of the ensemble.
    seed : int or None
        Seed of the ensemble; None draws fresh entropy (recorded in ``settings["seed"]``).
    workers : int or None
        Processes to spread the runs over; None: one per core (at most R).
    trajectories : bool or path
        Keep each run's trajectory in ``result.trajectories`` (an xarray Dataset); a path
        also writes it there (``.nc``: NetCDF, else CSV, long format).
    diagnostics : bool
        Also integrate each channel's exact rate along the path (the compensators of the
        event counts, in ``counters``); slower.
    progress : bool or None
        Progress bar on stderr (None or True: when stderr is a terminal).
    """

    name = "kmc"
    options = {
        "particles": Option(10**6, "tracer particles P of the simulated batch; system size "
                                   "Omega = P/C1_0, and P must be a multiple of the initial "
                                   "cluster size C1_0/C0_0", kind="int", low=2,
                            high=MAX_PARTICLES, high_open=False),
        "runs": Option(10, "independent runs R of the ensemble; the columns are ensemble "
                           "means, with _lo/_hi (2.5/97.5 % quantiles across runs) and _sem "
                           "(standard error of the mean) beside each", kind="int", low=1),
        "seed": Option(None, "seed of the ensemble; the same seed gives the same numbers "
                             "(default: fresh entropy, shown in the JSON metadata)",
                       kind="seed"),
        "workers": Option(None, "processes to spread the runs over (default: one per core)",
                          kind="int", low=1),
        "trajectories": Option(False, "also keep each run's trajectory (a file path: write it "
                                      "there; .nc: NetCDF, else CSV with columns run, theta, "
                                      "C0, C1, S, Cavg, Cavg_norm)", kind="output"),
        "diagnostics": Option(False, "integrate each channel's exact rate along the path "
                                     "(compensators of the event counts; slower)",
                              kind="bool", cli=False),
        "progress": Option(None, "progress bar on stderr (None: when stderr is a terminal)",
                           kind="any", cli=False),
    }

    def supports(self, model: MixingModel) -> str | None:
        return None

    def _solve(self, model, theta, particles, runs, seed, workers, trajectories, diagnostics,
               progress):
        system = System.of(model, particles)
        if workers is None:
            workers = min(runs, os.cpu_count() or 1)
        spec = SimulationSpec.of(model, system, diagnostics=diagnostics)
        entropy, seeds = run_seeds(seed, runs)
        clusters, free, counters = simulate_ensemble(spec, theta, seeds, workers, progress)
        mass = system.particles - free
        C0, C1, extra = ensemble_columns(clusters, mass, system.omega, model.c10,
                                         model.cavg0)
        totals = counters.sum(axis=0)
        ext = counters[:, RUN_COUNTERS.index("extinction_time")]
        counts = {f"events_{n}": int(totals[j]) for j, n in enumerate(RUN_COUNTERS[:6])}
        counts["events"] = sum(counts[f"events_{n}"] for n in RUN_COUNTERS[:4])
        counts["extinct_runs"] = int(np.count_nonzero(np.isfinite(ext)))
        if diagnostics:
            for j, n in enumerate(RUN_COUNTERS[7:], start=7):
                counts[n] = float(totals[j])
        message = (f"{runs} run(s) of P = {system.particles} tracer particles "
                   f"(Omega = {system.omega:.6g}, {system.clusters} initial clusters of "
                   f"{system.cluster_size}); seed entropy {entropy}; "
                   f"{counts['extinct_runs']} run(s) lost their last cluster")
        if runs < 2:
            message += "; no _sem columns with a single run"
        ds = None
        if trajectories is not False:
            ds = trajectories_dataset(theta, clusters / system.omega, mass / system.omega,
                                      counters, model)
            if trajectories is not True:
                write_trajectories(ds, trajectories)
        # whole particles: the mean cluster never holds less than two, so the continuous
        # model's validity horizon does not apply (C^avg = 0 only once every run is empty)
        return MixingResult(
            theta=theta, C0=C0, C1=C1, model=model, method=self.name, status=SUCCESS,
            message=message, extra=extra, counters=counts, validity_horizon=None,
            trajectories=ds,
            settings={"particles": system.particles, "runs": runs, "seed": int(entropy),
                      "workers": workers, "omega": system.omega,
                      "initial_clusters": system.clusters,
                      "initial_cluster_size": system.cluster_size})
