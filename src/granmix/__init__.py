"""granmix: cluster kinetics of granular mixing (McCoy & Madras, AIChE J. 51:406, 2005).

Quick use::

    import granmix
    model = granmix.MixingModel(nu=0, lam=0, alpha=10, beta=0.05, daughters=2)
    result = granmix.solve(model, theta=[0, 10, 100, 1000])
    result.to_dataframe()
"""

from .errors import GranmixError, InputFileError, ParameterError
from .kernels import FragmentationKernel
from .model import DimensionalModel, MixingModel
from .result import MixingResult
from .solvers import METHODS, choose_method, solve, theta_grid
from .solvers.batch import solve_batch

__version__ = "0.1.0"

__all__ = ["MixingModel", "DimensionalModel", "MixingResult", "FragmentationKernel", "solve",
           "choose_method", "theta_grid", "METHODS", "GranmixError", "ParameterError",
           "InputFileError", "__version__"]
__all__ += ["solve_batch"]
