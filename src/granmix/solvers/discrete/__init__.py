r"""The particle-resolved model: a population balance over integer cluster sizes.

The moment equations (Eqs. 23-27 of McCoy & Madras 2005) treat cluster mass as continuous.
This solver follows the exact integer-size counterpart of Eqs. 3-4 and 9: clusters hold
i >= 2 whole particles, free particles are counted apart, and the full size distribution
:math:`C_i(\theta)` is computed.

The model (dimensionless, Eq. 22)
---------------------------------
:math:`C_i` is the scaled number concentration of clusters of i >= 2 particles
(:math:`c_i/m_f^{(0)}`) and S that of free particles (:math:`m^{(0)}/m_f^{(0)}`). All rates
are per cluster of i particles and per unit θ:

* **detachment** i → (i−1) + one free particle, at rate :math:`i^\lambda` (from
  :math:`\kappa_d x^\lambda/\kappa_d x_m^\lambda`); a cluster of 2 gives two free particles;
* **attachment** i + free particle → i+1, at rate :math:`i^\lambda S` (from
  :math:`\kappa_g x^\lambda m^{(0)}/\kappa_d x_m^\lambda`, with
  :math:`m_f^{(0)} = \kappa_d/\kappa_g`);
  free particles do not pair up into new clusters;
* **aggregation** i + j → i+j with the rates of Eq. 9, a constant kernel 2α per unordered
  pair of clusters:

  .. math::

     \Bigl(\frac{dC_k}{d\theta}\Bigr)_{agg} = \alpha \sum_{i+j=k} C_i C_j - 2\alpha C_k C^{(0)},

  so that aggregation alone gives :math:`dC^{(0)}/d\theta = -\alpha (C^{(0)})^2` (Eq. 23);
* **breakage** at rate :math:`\beta i^\nu`: the i particles are split multinomially over N
  parts with probabilities drawn from Dirichlet(q, ..., q) (power-law product kernel, Eq. 5a)
  or Dirichlet(q, 1, ..., 1) (power-law sum kernel, Eq. 5b); empty parts vanish, parts of one
  particle are free particles, and a split that leaves all i particles in one part changes
  nothing. Each part's count is beta-binomial, so with :math:`p_j(i)` the expected number of
  parts holding j particles (:meth:`~granmix.kernels.FragmentationKernel.part_count_pmf`)

  .. math::

     \Bigl(\frac{dC_j}{d\theta}\Bigr)_{br} = -\beta j^\nu C_j
       + \beta\sum_{i \ge j} i^\nu p_j(i)\,C_i,
     \qquad
     \Bigl(\frac{dS}{d\theta}\Bigr)_{br} = \beta \sum_i i^\nu p_1(i)\,C_i ;

* **mass balance** :math:`S + \sum_{i\ge2} i\,C_i = C^{(1)}_0` (Eq. 26). S is integrated from
  its own rate equation (the discrete Eq. 10) and the balance is checked, not imposed.

Initially all :math:`C^{(0)}_0` clusters hold :math:`C^{(1)}_0/C^{(0)}_0` particles (Eq. 13),
which must be an integer. Each process can be switched off with the model's switches.
For large clusters the model approaches the continuous Eqs. 3-4: :math:`\sum_j p_j(i) = N`
counts empty parts and free particles too, so breakage adds fewer than N − 1 clusters for
small parents, and a cluster of 2 particles that loses one is gone, whereas the continuous
model conserves its cluster number under detachment.

Numerics
--------
``mode="full"`` solves one equation per integer size 2..``max_size``: the reference. The
default ``mode="sectional"`` keeps the integer classes up to ``exact_max`` and uses geometric
sections above it (``sections_per_doubling`` pivots per factor of two, integer pivots, the
initial size a pivot), so that clusters of 10^6 particles take a few hundred classes:

* every event's products are placed on the pivots with the fixed-pivot rule (Kumar &
  Ramkrishna 1996): a product of size v between pivots :math:`x_l \le v \le x_{l+1}` goes to
  both with weights that conserve number and mass. This covers fragments and aggregates;
  aggregates larger than the top pivot are not formed (the pair's rate is zero), so number
  and mass are conserved exactly, and the mass near the top is reported. Pairs whose rate
  is so small that all of them together could move less than 1e-3 of the absolute
  tolerance over the run are skipped whole (both clusters and the aggregate), which keeps
  number and mass exact and saves most of the pair loop in the empty tail;
* the ±1 shifts of detachment and attachment are taken together: per unit θ a cluster at
  pivot x drifts by :math:`m = (S-1)x^\lambda` and spreads by :math:`V = (1+S)x^\lambda`
  (mean and variance of its shifts). It moves to the neighbouring pivots, a distance
  :math:`\Delta_\pm` away, at rates that match m exactly (so number and mass are exact)
  and V where the rates can stay non-negative (:meth:`DiscreteSystem.drift_weights`); on
  the exact classes (:math:`\Delta_\pm = 1`) these are the events themselves. In wide
  sections early on (S small) matching V would need a negative rate: the move is then
  upwind, with a limited anti-diffusive transfer that cannot make a concentration negative
  (:meth:`DiscreteSystem._antidiffusion`). Treating attachment and detachment as two
  separate upwind moves would make each cluster random-walk by a section width per event
  once S ≈ 1, when the two nearly cancel; that spread the sizes over decades and made
  :math:`C^{(1)}` depend on the top of the grid by a factor of five.

The stiff system (rates up to :math:`\beta\,i_{max}^\nu` and :math:`i_{max}^\lambda`) is
integrated by scipy's BDF with the exact dense Jacobian; at an accuracy of 3e-3 or looser
(the coarse path) by a compiled Rosenbrock-W method (:mod:`.rosenbrock`) on fewer
sections. Tiny negative values of the integration error (below the absolute tolerance) are
set to zero in the output; a larger
negative value is an error, never returned. The driver (:mod:`.solver`) grows the grid's
top during the integration, keeps the absolute tolerance relative to the current cluster
number, follows the late decay of a dispersing system in closed form once it has reached
its leading eigenmode (:mod:`.eigenmode`), stops with a status at
``max_steps``/``time_limit`` or when the step size collapses, and estimates the error of
each sectional result from half the section density.

Modules: :mod:`.grid` (pivots), :mod:`.fragments` (where broken clusters' parts go, built
in O(classes²)), :mod:`.eigenmode` (the late decay),
:mod:`.system` (right side and Jacobian), :mod:`.solver` (integration and result),
:mod:`.rosenbrock` (the compiled stepper of the coarse path),
:mod:`.output` (progress bar, xarray), :mod:`._numba` (compiled loops). The rate laws come
from :mod:`granmix.rates`.

Notes
-----
The paper writes only the continuous balance (Eqs. 3, 4, 9); this integer form is the one
its text implies (particles of mass :math:`x_m`, the monomer balance of Eq. 4 kept apart
from the clusters). Two choices follow the continuous equations where the discrete picture
leaves room: free particles only attach to clusters (Eq. 3 has no term pairing two
monomers, Eq. 4 none consuming two), and Eq. 9's aggregation term, written for the
continuous density, is taken with i, j >= 2 only.
"""

from .fragments import fragment_operator
from .grid import MODES, SizeGrid, initial_cluster_size, make_grid
from .solver import DiscreteSolver
from .system import DiscreteSystem

__all__ = ["MODES", "DiscreteSolver", "DiscreteSystem", "SizeGrid", "fragment_operator",
           "initial_cluster_size", "make_grid"]
