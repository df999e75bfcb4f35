r"""Standard deviations of the measured mixing quantities, from the random relabellings.

Every snapshot is measured once as it is and R times after relabelling as many random
particles as there are tracers (:func:`~granmix.particles.clusters.random_relabellings`).
The relabellings give, besides the baseline's mean, the scatter of a *random configuration
on the same packing*: the sample variances :math:`v_f` of ``frac_single`` and :math:`v_m`
of ``mean_cluster_size`` over the R relabellings. They are pooled over the series,
:math:`V_f = \overline{v_f}` and :math:`V_m = \overline{v_m}` (R − 1 degrees of freedom per
snapshot, so the pooled value is much steadier than one snapshot's).

Estimator (delta method)
------------------------
With :math:`f` the measured ``frac_single`` and :math:`\bar f` the mean over R
relabellings, :math:`S = f/\bar f`. The measured configuration's own sampling noise is taken
as that of a random configuration on the same packing, :math:`\mathrm{Var}(f) = V_f`; the
baseline is a mean of R independent draws, :math:`\mathrm{Var}(\bar f) = V_f/R`, and the
two are independent. So

.. math::

    \sigma_S^2 = \frac{V_f}{\bar f^{2}} + \frac{f^2}{\bar f^{4}}\frac{V_f}{R}
               = \frac{V_f}{\bar f^{2}}\left(1 + \frac{S^2}{R}\right),

and :math:`\sigma_\mathrm{intensity} = \sigma_S` (intensity = 1 − S). For the scale of
segregation :math:`C^{avg}/C^{avg}_0 = m/m_0` (no baseline enters),
:math:`\sigma_\mathrm{scale} = \sqrt{V_m}/m_0`; for
``scale_excess`` :math:`= (m - \bar m)/e_0` with :math:`e_0 = m_0 - \bar m_0`,
:math:`\sigma^2 = V_m (1 + 1/R)/e_0^2`. The first snapshot's :math:`m_0` and :math:`e_0`
are held fixed: a compact lump's mean cluster size is far above its noise.

The baseline's share of :math:`\sigma_S` is :math:`S/\sqrt{R + S^2}`; it is at most a third
when :math:`R \ge 8S^2`, i.e. R ≥ 12 for every S up to 1.2 (the largest S that
``granmix fit`` reads as noise around full mixing): :data:`DEFAULT_RELABELS`.

Notes
-----
The estimator is exact in expectation for a random configuration (the plateau at full
mixing), which is where the noise matters for telling rate laws apart; it is checked there
against the scatter of independent random configurations, on a lattice of 512 tracers and
on the LIGGGHTS drum's packing at its own 82 tracers (``tests/test_particles_series.py``).
Before full mixing it overstates the measurement's own noise: tracers still in a compact
cluster are never single and add no scatter, so with part of the drum's 82 tracers in one
cluster and the rest at random S scatters 1.6× less than σ_S at S = 0.68 and 5× less at
S = 0.16 (the slow test there). A fit's χ²/dof then falls below 1 and its verdict says so.
The run-to-run variability of a DEM realisation comes on top of the configuration's noise
and is measured only by replicate runs.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError

#: Default relabellings per snapshot: the baseline adds at most a third of sigma_S for S <= 1.2.
DEFAULT_RELABELS = 12
#: Largest S for which DEFAULT_RELABELS meets the one-third rule (R >= 8 S^2).
S_MAX = 1.2


def relabels_needed(s_max: float = S_MAX) -> int:
    """Least R with baseline SD ≤ σ_S/3 for every S ≤ ``s_max``: R ≥ 8 s_max²."""
    return max(2, math.ceil(8.0 * s_max ** 2 - 1e-12))


def baseline_share(S, relabels: int) -> np.ndarray:
    """The baseline's standard deviation over σ_S: S/sqrt(R + S²)."""
    S = np.asarray(S, dtype=float)
    return np.abs(S) / np.sqrt(relabels + S ** 2)


def pooled_variance(per_snapshot: list[np.ndarray]) -> float:
    """Mean over snapshots of the sample variance (ddof 1) over the relabellings."""
    v = [float(np.var(x, ddof=1)) for x in per_snapshot if len(x) >= 2]
    if not v:
        raise ParameterError("the noise columns need at least 2 random relabellings per "
                             "snapshot (--relabels >= 2)")
    return float(np.mean(v))


def sigma_columns(table, var_frac_single: float, var_mean_size: float,
                  relabels: int) -> dict[str, np.ndarray]:
    """``sigma_S``, ``sigma_intensity``, ``sigma_scale``, ``sigma_scale_excess`` of ``table``.

    ``table`` holds ``S``, ``frac_single_random``, ``mean_cluster_size``,
    ``mean_cluster_size_random`` and ``n_tracer`` (first row: the initial state); see the
    module docstring. Each pooled variance is floored at the rounding variance of a count
    over the tracers, 1/(12 n²), so that a σ is never 0.
    """
    n_tr = float(table["n_tracer"].iloc[0])
    var_frac_single = max(var_frac_single, 1.0 / (12.0 * n_tr ** 2))
    var_mean_size = max(var_mean_size, 1.0 / (12.0 * n_tr ** 2))
    S = table["S"].to_numpy(dtype=float)
    f_r = table["frac_single_random"].to_numpy(dtype=float)
    m0 = float(table["mean_cluster_size"].iloc[0])
    e0 = m0 - float(table["mean_cluster_size_random"].iloc[0])
    sigma_S = np.sqrt(var_frac_single / f_r ** 2 * (1.0 + S ** 2 / relabels))
    n = S.size
    return {"sigma_S": sigma_S, "sigma_intensity": sigma_S.copy(),
            "sigma_scale": np.full(n, math.sqrt(var_mean_size) / m0),
            "sigma_scale_excess": np.full(n, math.sqrt(var_mean_size * (1.0 + 1.0 / relabels))
                                          / e0)}
