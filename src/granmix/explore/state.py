r"""What the explorer shows, as one plain record: :class:`ExploreState`.

The state is the single source of a view. It is read from and written to the page's URL
(:meth:`ExploreState.from_query`, :meth:`ExploreState.to_query`), so a link reproduces the
view, and it gives the exact ``granmix solve`` command line of the curve on screen
(:meth:`ExploreState.solve_command`). Nothing here imports Bokeh.

The model's parameters are those of :class:`~granmix.model.MixingModel` (Eq. 22):
α, β, N, ν, λ, the kernel and q, :math:`C^{(0)}_0`, :math:`C^{(1)}_0` and the four
processes. The θ grid is the one of ``granmix solve --theta-max --points [--log
--theta-min]`` (:func:`granmix.solvers.theta_grid`): geometric on a log θ axis, linear on
a linear one.
"""

from __future__ import annotations

import math
import shlex
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from ..errors import ParameterError
from ..kernels import KERNELS
from ..model import PROCESSES, MixingModel

#: MixingModel with every parameter at its default: the explorer starts there.
_MODEL_DEFAULTS = MixingModel()

#: Methods of the method menu; ``auto`` as in ``granmix solve``.
METHOD_CHOICES = ("auto", "analytic", "moments", "qmom", "discrete", "kmc")
#: Methods that run in a separate process, with a progress indicator and a cancel button.
SLOW_METHODS = ("discrete", "kmc")
#: Solver options of the explorer, by method; each is a ``granmix solve`` option too, so the
#: exported command reproduces the curves exactly. The moment ODEs run at rtol 1e-8: within
#: 1e-6 relative of the default solve (3e-14) on every preset's curves, far below what a plot
#: shows, at about 5x fewer steps than the default and a quarter less time than the paper
#: figures' 1e-10, which a slider move feels.
METHOD_OPTIONS = {"moments": {"rtol": 1e-8}}
#: Comparison curves: none, or a second method.
#: Options that change the work but not C0 and C1 (so not the exported command): the closed
#: forms skip the second moment C2, which the explorer does not draw (0.3 ms instead of 75);
#: QMOM skips its K + 1 error estimate on a slider move (half the time), which the explorer
#: computes next, apart (:func:`granmix.explore.compute.qmom_check`).
WORK_OPTIONS = {"analytic": {"second_moment": False}, "qmom": {"error_estimate": False}}
COMPARE_CHOICES = ("none", "analytic", "moments", "qmom", "discrete", "kmc")
SCALES = ("log", "linear")


@dataclass(frozen=True)
class ExploreState:
    """One view of the explorer: the model, the method, the θ range and the overlays.

    Parameters
    ----------
    alpha, beta, daughters, nu, lam, kernel, q, c00, c10, detachment, attachment, aggregation,
    breakage
        The dimensionless model (:class:`~granmix.model.MixingModel`, Eq. 22).
    method : str
        One of :data:`METHOD_CHOICES`.
    particles, runs, seed : float, int, int
        Options of the ``kmc`` method (tracer particles P, runs R, seed).
    theta_min, theta_max, points : float, float, int
        The θ grid: ``points`` values geometric from ``theta_min`` to ``theta_max`` plus
        θ = 0 when ``xscale`` is log, else linear from 0.
    xscale, yscale : {"log", "linear"}
        Axis scales of the three plots.
    compare : str
        A second method drawn for comparison (one of :data:`COMPARE_CHOICES`).
    preset : str
        Key of a paper figure family drawn as reference curves (``""``: none).
    dist_theta : float
        θ at which the size distribution of the discrete method is shown.
    """

    # the model's parameters start at MixingModel's own defaults (defined there, once)
    alpha: float = _MODEL_DEFAULTS.alpha
    beta: float = _MODEL_DEFAULTS.beta
    daughters: int = _MODEL_DEFAULTS.daughters
    nu: float = _MODEL_DEFAULTS.nu
    lam: float = _MODEL_DEFAULTS.lam
    kernel: str = _MODEL_DEFAULTS.kernel
    q: float = _MODEL_DEFAULTS.q
    c00: float = _MODEL_DEFAULTS.c00
    c10: float = _MODEL_DEFAULTS.c10
    detachment: bool = _MODEL_DEFAULTS.detachment
    attachment: bool = _MODEL_DEFAULTS.attachment
    aggregation: bool = _MODEL_DEFAULTS.aggregation
    breakage: bool = _MODEL_DEFAULTS.breakage
    method: str = "auto"
    particles: float = 1e5
    runs: int = 8
    seed: int = 1
    theta_min: float = 1e-3
    theta_max: float = 1e4
    points: int = 300
    xscale: str = "log"
    yscale: str = "log"
    compare: str = "none"
    preset: str = ""
    dist_theta: float = 1.0

    def __post_init__(self):
        for name, choices in (("method", METHOD_CHOICES), ("compare", COMPARE_CHOICES),
                              ("xscale", SCALES), ("yscale", SCALES), ("kernel", KERNELS)):
            if getattr(self, name) not in choices:
                raise ParameterError(f"invalid {name} {getattr(self, name)!r}: choose one of "
                                     f"{', '.join(choices)}")
        if not (self.points >= 2 and self.points <= 5000):
            raise ParameterError(f"points must be in [2, 5000], got {self.points}")
        if not self.theta_max > 0 or not math.isfinite(self.theta_max):
            raise ParameterError(f"theta_max must be > 0, got {self.theta_max:g}")
        if self.xscale == "log" and not 0 < self.theta_min < self.theta_max:
            raise ParameterError(f"theta_min must lie in (0, theta_max), got {self.theta_min:g}")
        if self.preset:
            from .presets import PRESETS

            if self.preset not in PRESETS:
                raise ParameterError(f"invalid preset {self.preset!r}: choose one of "
                                     f"{', '.join(PRESETS)}")
        self.model()  # validates the model's parameters (one line naming the problem)

    # --- the model and its solution --------------------------------------------------------
    def model_parameters(self) -> dict:
        """The keyword arguments of :class:`~granmix.model.MixingModel`."""
        return {f.name: getattr(self, f.name) for f in fields(MixingModel) if f.init}

    def model(self) -> MixingModel:
        """The validated :class:`~granmix.model.MixingModel` of this view."""
        return MixingModel(**self.model_parameters())

    def theta(self) -> np.ndarray:
        """The θ grid, exactly as ``granmix solve`` builds it from :meth:`grid_arguments`."""
        from ..solvers import theta_grid

        if self.xscale == "log":
            return theta_grid(self.theta_max, self.points, log=True, theta_min=self.theta_min)
        return theta_grid(self.theta_max, self.points)

    def resolved_method(self, method: str | None = None) -> str:
        """The solver that runs: ``auto`` resolved as :func:`granmix.solvers.choose_method`."""
        from ..solvers import choose_method

        method = method or self.method
        return choose_method(self.model()) if method == "auto" else method

    def solver_options(self, method: str, *, work: bool = True) -> dict:
        """The options passed to the solver ``method`` (a resolved name); without ``work``,
        only those that the ``granmix solve`` command line carries."""
        opts = dict(METHOD_OPTIONS.get(method, {}))
        if work:
            opts.update(WORK_OPTIONS.get(method, {}))
        if method == "kmc":
            opts.update(particles=self.particles, runs=self.runs, seed=self.seed, workers=1)
        return opts

    def with_(self, **changes) -> ExploreState:
        """A copy with some fields changed, validated again."""
        return replace(self, **changes)

    # --- the command line ------------------------------------------------------------------
    def grid_arguments(self) -> list[str]:
        """``--theta-max T --points P [--log --theta-min M]``."""
        args = ["--theta-max", _num(self.theta_max), "--points", str(self.points)]
        if self.xscale == "log":
            args += ["--log", "--theta-min", _num(self.theta_min)]
        return args

    def solve_arguments(self, method: str | None = None) -> list[str]:
        """The arguments of ``granmix solve`` that reproduce the curve of ``method``."""
        name = self.resolved_method(method)
        args = ["--alpha", _num(self.alpha), "--beta", _num(self.beta),
                "-N", str(self.daughters), "--nu", _num(self.nu), "--lam", _num(self.lam),
                "--kernel", self.kernel, "--q", _num(self.q), "--c00", _num(self.c00),
                "--c10", _num(self.c10)]
        args += [f"--no-{p}" for p in PROCESSES if not getattr(self, p)]
        args += self.grid_arguments()
        args += ["--method", name]
        for key, value in self.solver_options(name, work=False).items():
            args += [f"--{key.replace('_', '-')}", _num(value)]
        return args

    def solve_command(self, method: str | None = None) -> str:
        """The shell command ``granmix solve ...`` that reproduces the curve exactly."""
        return shlex.join(["granmix", "solve", *self.solve_arguments(method)])

    # --- the URL ---------------------------------------------------------------------------
    def to_query(self) -> dict[str, str]:
        """The fields that differ from the defaults, as URL query parameters."""
        default = ExploreState()
        out = {}
        for k, v in asdict(self).items():
            if v != getattr(default, k):
                out[k] = _num(v) if isinstance(v, (float, int)) and not isinstance(v, bool) \
                    else (("1" if v else "0") if isinstance(v, bool) else str(v))
        return out

    @classmethod
    def from_query(cls, query: dict) -> ExploreState:
        """Parse URL query parameters (str or bytes values, or lists of them).

        Unknown keys are ignored; a bad value raises :class:`ParameterError` naming it.
        """
        kw = {}
        types = {f.name: f.type for f in fields(cls)}
        for key, raw in query.items():
            if key not in types:
                continue
            if isinstance(raw, (list, tuple)):
                raw = raw[-1] if raw else ""
            if isinstance(raw, bytes):
                raw = raw.decode("utf-8", "replace")
            kw[key] = _parse(key, types[key], raw)
        return cls(**kw)


def _num(v) -> str:
    """A number as the shortest text that reads back to the same float (or int)."""
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return str(int(v))
    return repr(float(v))


def _parse(key: str, typ: str, raw: str):
    if typ == "bool":
        if raw.lower() in ("1", "true", "yes", "on"):
            return True
        if raw.lower() in ("0", "false", "no", "off"):
            return False
        raise ParameterError(f"{key} must be 0 or 1, got {raw!r}")
    if typ in ("float", "int"):
        try:
            x = float(raw)
        except ValueError:
            raise ParameterError(f"{key} must be a number, got {raw!r}") from None
        if not math.isfinite(x):
            raise ParameterError(f"{key} must be finite, got {raw!r}")
        if typ == "int":
            if x != round(x):
                raise ParameterError(f"{key} must be an integer, got {raw!r}")
            return int(round(x))
        return x
    return raw


def snap_exponent(value: float) -> float:
    """An exponent ν or λ from a slider, snapped to the nearest twelfth (2/3 exactly)."""
    return round(float(value) * 12.0) / 12.0


def snap_log(value: float, digits: int = 3) -> float:
    """``10**value`` from a log slider, rounded to ``digits`` significant digits."""
    return float(f"{10.0 ** float(value):.{digits}g}")
