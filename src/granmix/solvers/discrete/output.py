"""Progress bar and xarray output of the discrete solver."""

from __future__ import annotations

import math
from contextlib import contextmanager

import numpy as np

from .grid import SizeGrid


class LogThetaBar:
    """A tqdm bar advanced by the integrator's θ, on a log scale from 1e-3 to θ_end."""

    def __init__(self, t_end):
        from tqdm import tqdm

        self.lo = math.log(min(1e-3, t_end))
        self.span = (math.log(t_end) - self.lo) or 1.0  # t_end <= 1e-3: one log step
        self.bar = tqdm(total=1000, desc="discrete", unit="‰", disable=None, leave=False)
        self.done = 0

    def update(self, t):
        """Move the bar to θ = t."""
        if t > 0:
            pos = int(1000 * min(max((math.log(t) - self.lo) / self.span, 0.0), 1.0))
            if pos > self.done:
                self.bar.update(pos - self.done)
                self.done = pos


@contextmanager
def progress_bar(enabled, t_end):
    """A :class:`LogThetaBar` on stderr while the block runs, or None when not enabled."""
    if not enabled:
        yield None
        return
    bar = LogThetaBar(t_end)
    try:
        yield bar
    finally:
        bar.bar.close()


class DistributionBuilder:
    """Builds :func:`distribution_array` on first use of ``MixingResult.distribution`` (a
    result that is only printed never imports xarray); picklable."""

    def __init__(self, theta, grid: SizeGrid, C):
        self.theta, self.grid, self.C = theta, grid, C

    def __call__(self):
        return distribution_array(self.theta, self.grid, self.C)


def distribution_array(theta, grid: SizeGrid, C):
    """The size distribution as an xarray DataArray (dims theta, size)."""
    import xarray as xr

    return xr.DataArray(
        C, dims=("theta", "size"),
        coords={"theta": theta, "size": grid.pivots.astype(np.int32),
                "width": ("size", grid.widths)},
        name="C", attrs={
            "long_name": "scaled number concentration of clusters of each size",
            "description": "C_i = c_i/m_f: clusters of exactly `size` particles on exact "
                           "classes; on sections, the clusters represented by the pivot "
                           "(about `width` integer sizes). Free particles are S.",
            "exact_classes": int(grid.n_exact)})
