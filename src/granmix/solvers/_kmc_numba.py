r"""numba kernels of the exact stochastic simulation (method ``"kmc"``).

The state of one run is

* ``sz[:M]``: the sizes (particle counts, >= 2) of the M clusters, stored in blocks of
  dyadic size classes: class c holds sizes :math:`2^{c+1} \le i < 2^{c+2}` and occupies
  ``sz[start[c]:start[c+1]]``, with ``start[C] = M``. Without size-dependent rates
  (λ = ν = 0) there is one class and the order is arbitrary;
* ``istate``: the free particles and the event counters (``I_*`` below);
* ``fstate``: the time of the last event, the time of the pending next event, the
  compensators :math:`\int r_k\,d\theta` of the four channels and the extinction time
  (``F_*`` below).

Events are chosen by *composition-rejection* (Slepoy, Thompson & Plimpton, J. Chem. Phys.
128:205101, 2008) with majorants (thinning): each class c carries the rate bound
:math:`W_c = (2^{c+2}-1)^\lambda` per cluster, the total bound
:math:`\sum_c n_c W_c` is exact integer arithmetic times a constant, a class is chosen in
proportion to :math:`n_c W_c` (at most ~24 classes for 10^7 particles), a cluster uniformly
inside it, and the proposal is accepted with probability :math:`i^\lambda/W_c \ge 2^{-\lambda}`.
A rejected proposal is a null event: nothing changes, and the waiting times stay exact
(thinning of a Poisson process). For λ = 0 (or ν = 0) every cluster has the same rate and the
choice is a uniform index, with no rejection. Moving a cluster between classes after a
±1 change swaps it with the block boundary, O(1); inserting or removing one costs at most
one move per class.

The pending event time is part of the state, so a run advanced in several calls (for the
progress bar) draws the same random numbers as a run advanced in one call.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, uint64

# --- istate slots --------------------------------------------------------------------------
I_FREE = 0       # free tracer particles n_f (S = n_f / Omega)
I_DET = 1        # detachment events
I_ATT = 2        # attachment events
I_AGG = 3        # aggregation events
I_BRK = 4        # breakage events (including splits that change nothing)
I_BRK_NULL = 5   # breakage events that left all particles in one part
I_REJ = 6        # rejected proposals (thinning)
I_PARTICLES = 7  # P, the tracer particles of the system (constant)
N_ISTATE = 8

# --- fstate slots --------------------------------------------------------------------------
F_T = 0          # time of the last event performed
F_TNEXT = 1      # time of the pending event (inf when nothing can happen)
F_LDET = 2       # compensators: integral of the exact channel rates (diagnostics only)
F_LATT = 3
F_LAGG = 4
F_LBRK = 5
F_SLAM = 6       # sum over clusters of i^lam (diagnostics only)
F_SNU = 7        # sum over clusters of i^nu (diagnostics only)
F_EXT = 8        # theta at which the last cluster vanished (inf if it has not)
N_FSTATE = 9

# fragmentation families of the kernel
FAM_PRODUCT = 0       # Dirichlet(q, ..., q)
FAM_SUM = 1           # Dirichlet(q, 1, ..., 1)
FAM_EQUAL = 2         # probabilities 1/N (q = inf)
FAM_RANDOM_BINARY = 3  # product, N = 2, q = 1: beta-binomial(i, 1, 1) is uniform on 0..i

#: sizes below this use the power tables; larger ones call pow
TABLE_SIZE = 1 << 16


@njit(cache=True, error_model="numpy")
def bit_length(x):
    """Number of bits of the positive integer x (exact below 2^53)."""
    return math.frexp(float(x))[1]


@njit(cache=True, error_model="numpy")
def size_class(s, n_classes):
    """Dyadic class of size s >= 2 (0 when there is a single class)."""
    if n_classes == 1:
        return 0
    return bit_length(s) - 2


@njit(cache=True, error_model="numpy")
def index_below(w, m):
    """floor(w) for w uniform on [0, m), kept below m against rounding."""
    p = int(w)
    return m - 1 if p >= m else p


@njit(cache=True, error_model="numpy")
def power(s, table, exponent):
    """s**exponent from the table for small s."""
    if s < table.size:
        return table[s]
    return float(s) ** exponent


@njit(cache=True, error_model="numpy")
def uniform(rng):
    """A double uniform on [0, 1) from the xoshiro256+ state ``rng`` (4 x uint64).

    xoshiro256+ (Blackman & Vigna 2018), the top 53 bits. The event loop draws from it;
    numba's own generator (seeded per run) draws the gamma and binomial variates of a split.
    """
    s0 = rng[0]
    s1 = rng[1]
    s2 = rng[2]
    s3 = rng[3]
    result = s0 + s3
    t = s1 << uint64(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = (s3 << uint64(45)) | (s3 >> uint64(19))
    rng[0] = s0
    rng[1] = s1
    rng[2] = s2
    rng[3] = s3
    return float(result >> uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True, error_model="numpy")
def exponential(rng):
    """A standard exponential variate, -log(1 - U)."""
    return -math.log(1.0 - uniform(rng))


@njit(cache=True, error_model="numpy")
def seed(value):
    """Seed numba's generator (per thread and process) for one run."""
    np.random.seed(value)


@njit(cache=True, error_model="numpy")
def remove_at(sz, start, p, c, track):
    """Remove the cluster at position p of class c; return the new position of ``track``."""
    n_classes = start.size - 1
    h = start[c + 1] - 1
    if h == track:
        track = p
    sz[p] = sz[h]
    start[c + 1] -= 1
    for k in range(c + 1, n_classes):
        j = start[k + 1] - 1
        if j == track:
            track = h
        sz[h] = sz[j]
        h = j
        start[k + 1] -= 1
    return track


@njit(cache=True, error_model="numpy")
def insert(sz, start, s, c):
    """Append a cluster of size s to class c (capacity must allow one more)."""
    n_classes = start.size - 1
    h = start[n_classes]
    start[n_classes] += 1
    for k in range(n_classes - 1, c, -1):
        j = start[k]
        sz[h] = sz[j]
        h = j
        start[k] += 1
    sz[h] = s


@njit(cache=True, error_model="numpy")
def move_up(sz, start, p, c):
    """Move the cluster at p from class c to class c + 1 (its size crossed 2^{c+2})."""
    h = start[c + 1] - 1
    tmp = sz[h]
    sz[h] = sz[p]
    sz[p] = tmp
    start[c + 1] -= 1


@njit(cache=True, error_model="numpy")
def move_down(sz, start, p, c):
    """Move the cluster at p from class c to class c - 1 (its size fell below 2^{c+1})."""
    j = start[c]
    tmp = sz[j]
    sz[j] = sz[p]
    sz[p] = tmp
    start[c] += 1


@njit(cache=True, error_model="numpy")
def grow(sz, need):
    """A copy of sz with capacity for at least ``need`` clusters."""
    cap = max(2 * sz.size, need, 16)
    out = np.empty(cap, dtype=sz.dtype)
    out[:sz.size] = sz
    return out


@njit(cache=True, error_model="numpy")
def class_bound(start, weights):
    """Majorant sum_c n_c W_c of the total weight of the clusters."""
    total = 0.0
    for c in range(start.size - 1):
        total += (start[c + 1] - start[c]) * weights[c]
    return total


@njit(cache=True, error_model="numpy")
def pick(sz, start, w, bound, weights, table, exponent, rng):
    """Choose a cluster with weight i^exponent: position p and class c (p = -1: rejected).

    ``w`` is uniform on [0, bound), bound = sum_c n_c W_c. The class is found by its share
    n_c W_c, the cluster uniformly inside it, and it is accepted with probability
    i^exponent / W_c.
    """
    n_classes = start.size - 1
    if w >= bound:
        w = math.nextafter(bound, 0.0)
    last = -1
    for c in range(n_classes):
        n_c = start[c + 1] - start[c]
        if n_c == 0:
            continue
        last = c
        share = n_c * weights[c]
        if w < share:
            j = int(w / weights[c])
            if j >= n_c:
                j = n_c - 1
            p = start[c] + j
            if uniform(rng) * weights[c] < power(sz[p], table, exponent):
                return p, c
            return -1, c
        w -= share
    # rounding left w past the last class: take the last cluster of the last non-empty one
    p = start[last + 1] - 1
    if uniform(rng) * weights[last] < power(sz[p], table, exponent):
        return p, last
    return -1, last


@njit(cache=True, error_model="numpy")
def draw_split(i, n_parts, family, q, parts, probs, suffix, rng):
    """Particle counts of the N parts of a cluster of i: multinomial with Dirichlet weights.

    Product kernel: Dirichlet(q, ..., q); sum kernel: Dirichlet(q, 1, ..., 1); equal
    fragments: probabilities 1/N. The multinomial is drawn as a chain of binomials.
    """
    if family == FAM_RANDOM_BINARY:
        a = int(uniform(rng) * (i + 1))
        if a > i:
            a = i
        parts[0] = a
        parts[1] = i - a
        return
    if family == FAM_EQUAL:
        for k in range(n_parts):
            probs[k] = 1.0
    else:
        total = 0.0
        for k in range(n_parts):
            shape = q if (family == FAM_PRODUCT or k == 0) else 1.0
            g = np.random.gamma(shape, 1.0)
            probs[k] = g
            total += g
        if not total > 0.0:  # every gamma variate underflowed (tiny q): one part takes all
            j = int(uniform(rng) * n_parts)
            if j >= n_parts:
                j = n_parts - 1
            for k in range(n_parts):
                parts[k] = 0
            parts[j] = i
            return
    acc = 0.0
    for k in range(n_parts - 1, -1, -1):
        acc += probs[k]
        suffix[k] = acc
    rem = i
    for k in range(n_parts - 1):
        if rem == 0:
            parts[k] = 0
            continue
        pk = probs[k] / suffix[k] if suffix[k] > 0.0 else 0.0
        if pk >= 1.0:
            x = rem
        elif pk <= 0.0:
            x = 0
        else:
            x = np.random.binomial(rem, pk)
        parts[k] = x
        rem -= x
    parts[n_parts - 1] = rem


@njit(cache=True, error_model="numpy")
def sample_splits(i, draws, n_parts, family, q, rng, split_seed):
    """``draws`` splits of a cluster of i particles, as an array (draws, N) (for tests)."""
    seed(split_seed)
    out = np.empty((draws, n_parts), dtype=np.int64)
    parts = np.empty(n_parts, dtype=np.int64)
    probs = np.empty(n_parts)
    suffix = np.empty(n_parts)
    for d in range(draws):
        draw_split(i, n_parts, family, q, parts, probs, suffix, rng)
        out[d] = parts
    return out


@njit(cache=True, error_model="numpy")
def channel_rates(sz, start, istate, omega, rates, w_lam, w_nu, lam_uniform, nu_uniform):
    """Majorant rates of detachment, attachment, aggregation, breakage, and the bounds."""
    det_on, att_on, alpha, beta = rates.detachment, rates.attachment, rates.alpha, rates.beta
    m = start[start.size - 1]
    g = float(m) if lam_uniform else class_bound(start, w_lam)
    b = float(m) if nu_uniform else class_bound(start, w_nu)
    r_det = det_on * g
    r_att = att_on * (istate[I_FREE] / omega) * g
    r_agg = alpha * m * (m - 1) / omega
    r_brk = beta * b
    return r_det, r_att, r_agg, r_brk, g, b


@njit(cache=True, error_model="numpy")
def exact_sums(sz, start, lam, nu):
    """Sum over clusters of i^lam and i^nu, from scratch (diagnostics)."""
    s_lam = 0.0
    s_nu = 0.0
    for p in range(start[start.size - 1]):
        s_lam += float(sz[p]) ** lam
        s_nu += float(sz[p]) ** nu
    return s_lam, s_nu


@njit(cache=True, error_model="numpy")
def begin(sz, start, istate, fstate, omega, rates, w_lam, w_nu, rng, split_seed, diagnostics):
    """Seed the split generator and draw the first event time of a run at θ = 0.

    ``rates`` is the model's :class:`~granmix.rates.Rates` record.
    """
    seed(split_seed)
    lam, nu = rates.lam, rates.nu
    lam_uniform = lam == 0.0
    nu_uniform = nu == 0.0
    r_det, r_att, r_agg, r_brk, _, _ = channel_rates(
        sz, start, istate, omega, rates, w_lam, w_nu, lam_uniform, nu_uniform)
    total = r_det + r_att + r_agg + r_brk
    fstate[F_T] = 0.0
    fstate[F_TNEXT] = exponential(rng) / total if total > 0.0 else np.inf
    fstate[F_EXT] = np.inf if start[start.size - 1] > 0 else 0.0
    if diagnostics:
        s_lam, s_nu = exact_sums(sz, start, lam, nu)
        fstate[F_SLAM] = s_lam
        fstate[F_SNU] = s_nu


@njit(cache=True, error_model="numpy")
def _compensate(fstate, istate, sz, start, dt, omega, det_on, att_on, alpha, beta):
    """Add the exact channel rates times dt to the compensators (diagnostics)."""
    m = start[start.size - 1]
    fstate[F_LDET] += det_on * fstate[F_SLAM] * dt
    fstate[F_LATT] += att_on * (istate[I_FREE] / omega) * fstate[F_SLAM] * dt
    fstate[F_LAGG] += alpha * m * (m - 1) / omega * dt
    fstate[F_LBRK] += beta * fstate[F_SNU] * dt


@njit(cache=True, error_model="numpy")
def advance(sz, start, istate, fstate, theta, k,  # noqa: C901 - the hot loop is one kernel
            out_clusters, out_free, max_events, omega, rates, family, q, pow_lam, pow_nu,
            w_lam, w_nu, rng, diagnostics):
    """Advance one run through the grid points theta[k:], performing at most max_events.

    ``rates`` is the model's :class:`~granmix.rates.Rates` record (the rate laws of
    :mod:`granmix.rates`: detachment ``i^λ``, attachment ``S i^λ``, aggregation
    ``2α/Ω`` per pair, breakage ``β i^ν``), ``family`` and ``q`` the split rule
    (``FAM_*``).

    Records the cluster number M and the free particles n_f at each grid point passed.
    Returns the index of the next grid point to record (``theta.size`` when the run is
    complete). It also returns early, before the pending event, when ``sz`` has no room for
    the N parts of a breakage: the caller enlarges it (:func:`grow`) and calls again.

    The hot path calls no helper that takes arrays and branches: numba would pair such a
    call with atomic reference-count updates, which cost more than the event itself.
    """
    det_on, att_on, alpha, beta = rates.detachment, rates.attachment, rates.alpha, rates.beta
    lam, nu, n_parts = rates.lam, rates.nu, int(rates.daughters)
    n_theta = theta.size
    n_classes = start.size - 1
    lam_uniform = lam == 0.0
    nu_uniform = nu == 0.0
    parts = np.empty(n_parts, dtype=np.int64)
    probs = np.empty(n_parts)
    suffix = np.empty(n_parts)
    t = fstate[F_T]
    t_next = fstate[F_TNEXT]
    n_free = istate[I_FREE]
    n_det = istate[I_DET]
    n_att = istate[I_ATT]
    n_agg = istate[I_AGG]
    n_brk = istate[I_BRK]
    n_brk_null = istate[I_BRK_NULL]
    n_rej = istate[I_REJ]
    inv_omega = 1.0 / omega
    n_events = 0
    # the rates of the current state, which drew t_next
    r_det, r_att, r_agg, r_brk, g, b = channel_rates(
        sz, start, istate, omega, rates, w_lam, w_nu, lam_uniform, nu_uniform)
    while True:
        m = start[n_classes]
        while k < n_theta and theta[k] < t_next:
            out_clusters[k] = m
            out_free[k] = n_free
            k += 1
        if k == n_theta:
            if diagnostics and theta[n_theta - 1] > t:
                istate[I_FREE] = n_free
                _compensate(fstate, istate, sz, start, theta[n_theta - 1] - t, omega,
                            det_on, att_on, alpha, beta)
                t = theta[n_theta - 1]
            break
        if n_events >= max_events or m + n_parts > sz.size:
            break  # budget spent, or the caller must enlarge sz before the next event
        # --- perform the pending event at t_next ------------------------------------------
        if diagnostics:
            istate[I_FREE] = n_free
            _compensate(fstate, istate, sz, start, t_next - t, omega, det_on, att_on,
                        alpha, beta)
        t = t_next
        n_events += 1
        v = uniform(rng) * (r_det + r_att + r_agg + r_brk)
        if v < r_det + r_att:
            # detachment or attachment: a cluster chosen with weight i^lam
            detach = v < r_det
            w = v / det_on if detach else (v - r_det) / (att_on * n_free * inv_omega)
            if lam_uniform:
                p = index_below(w, m)
                c = size_class(sz[p], n_classes)
            else:
                p, c = pick(sz, start, w, g, w_lam, pow_lam, lam, rng)
            if p < 0:
                n_rej += 1
            else:
                s = sz[p]
                if detach:
                    n_det += 1
                    if diagnostics:
                        fstate[F_SLAM] -= power(s, pow_lam, lam)
                        fstate[F_SNU] -= power(s, pow_nu, nu)
                    if s == 2:
                        remove_at(sz, start, p, c, -1)
                        n_free += 2
                        if m == 1:
                            fstate[F_EXT] = t
                    else:
                        sz[p] = s - 1
                        n_free += 1
                        if diagnostics:
                            fstate[F_SLAM] += power(s - 1, pow_lam, lam)
                            fstate[F_SNU] += power(s - 1, pow_nu, nu)
                        if n_classes > 1 and (s & (s - 1)) == 0:
                            move_down(sz, start, p, c)
                else:
                    n_att += 1
                    sz[p] = s + 1
                    n_free -= 1
                    if diagnostics:
                        fstate[F_SLAM] += power(s + 1, pow_lam, lam) - power(s, pow_lam, lam)
                        fstate[F_SNU] += power(s + 1, pow_nu, nu) - power(s, pow_nu, nu)
                    if n_classes > 1 and ((s + 1) & s) == 0:
                        move_up(sz, start, p, c)
        elif v < r_det + r_att + r_agg:
            # aggregation of a uniformly chosen unordered pair
            n_agg += 1
            p1 = index_below(uniform(rng) * m, m)
            p2 = index_below(uniform(rng) * (m - 1), m - 1)
            if p2 >= p1:
                p2 += 1
            s1 = sz[p1]
            s2 = sz[p2]
            if diagnostics:
                fstate[F_SLAM] += (power(s1 + s2, pow_lam, lam) - power(s1, pow_lam, lam)
                                   - power(s2, pow_lam, lam))
                fstate[F_SNU] += (power(s1 + s2, pow_nu, nu) - power(s1, pow_nu, nu)
                                  - power(s2, pow_nu, nu))
            p2 = remove_at(sz, start, p1, size_class(s1, n_classes), p2)
            remove_at(sz, start, p2, size_class(s2, n_classes), -1)
            insert(sz, start, s1 + s2, size_class(s1 + s2, n_classes))
        else:
            # breakage of a cluster chosen with weight i^nu
            w = (v - r_det - r_att - r_agg) / beta
            if w < 0.0:
                w = 0.0
            if nu_uniform:
                p = index_below(w, m)
                c = size_class(sz[p], n_classes)
            else:
                p, c = pick(sz, start, w, b, w_nu, pow_nu, nu, rng)
            if p < 0:
                n_rej += 1
            else:
                n_brk += 1
                s = sz[p]
                draw_split(s, n_parts, family, q, parts, probs, suffix, rng)
                largest = 0
                for j in range(n_parts):
                    if parts[j] > largest:
                        largest = parts[j]
                if largest == s:
                    n_brk_null += 1
                else:
                    remove_at(sz, start, p, c, -1)
                    if diagnostics:
                        fstate[F_SLAM] -= power(s, pow_lam, lam)
                        fstate[F_SNU] -= power(s, pow_nu, nu)
                    for j in range(n_parts):
                        x = parts[j]
                        if x == 1:
                            n_free += 1
                        elif x >= 2:
                            insert(sz, start, x, size_class(x, n_classes))
                            if diagnostics:
                                fstate[F_SLAM] += power(x, pow_lam, lam)
                                fstate[F_SNU] += power(x, pow_nu, nu)
                    if start[n_classes] == 0:
                        fstate[F_EXT] = t
        # --- the rates of the new state, and the time of the next event -------------------
        m = start[n_classes]
        if lam_uniform:
            g = float(m)
        else:
            g = 0.0
            for c in range(n_classes):
                g += (start[c + 1] - start[c]) * w_lam[c]
        if nu_uniform:
            b = float(m)
        else:
            b = 0.0
            for c in range(n_classes):
                b += (start[c + 1] - start[c]) * w_nu[c]
        r_det = det_on * g
        r_att = att_on * (n_free * inv_omega) * g
        r_agg = alpha * (m * (m - 1)) * inv_omega
        r_brk = beta * b
        total = r_det + r_att + r_agg + r_brk
        t_next = t + exponential(rng) / total if total > 0.0 else np.inf
    istate[I_FREE] = n_free
    istate[I_DET] = n_det
    istate[I_ATT] = n_att
    istate[I_AGG] = n_agg
    istate[I_BRK] = n_brk
    istate[I_BRK_NULL] = n_brk_null
    istate[I_REJ] = n_rej
    fstate[F_T] = t
    fstate[F_TNEXT] = t_next
    return k
