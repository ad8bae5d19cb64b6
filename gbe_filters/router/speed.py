"""Energy-optimal cruising speed per edge, vectorised (paper Section V.B, eq 10).

Per unit distance the grey-box energy is (eq 10)::

    E(v) = b_-1 / v + b_0 + b_1 v + b_2 v^2 + b_3 (v + w)^3,

and a time price mu (J/s) adds ``mu d_u / v``.  So the speed that minimises
energy + mu * time over ``[lo, hi]`` minimises::

    f(v) = a / v + b_1 v + b_2 v^2 + b_3 (v + w)^3,   a = b_-1 + mu d_u

(b_0, which holds the grade, does not move the optimum).  Where f is
certified convex on [lo, hi] -- the lower bound of
``f''(v) = 2a/v^3 + 2 b_2 + 6 b_3 (v + w)`` over the interval is > 0, true for
physics-like coefficients -- the minimiser is the root of f' clipped to the
bounds, found by safeguarded Newton (a few vectorised iterations).  On the
other edges (e.g. the tail regime's cubic with v + w < 0, or odd fitted
coefficients) the global minimum is taken over the bounds and every real root
in (lo, hi) of the quartic ``v^2 f'(v)`` (companion-matrix eigenvalues), so
the result is exact for any coefficients.

With the tail basis ``"signed-square"`` (b_3 v_r|v_r|, see
:func:`gbe_filters.model.greybox.tail_term`) the interval is split at v = -w and
each piece, a quadratic in (v + w), is solved as above.
"""

from __future__ import annotations

import numpy as np

from gbe_filters.model.greybox import tail_term


def unit_objective(
    beta: np.ndarray, v: np.ndarray, wind: np.ndarray, a: np.ndarray | None = None, tail_basis: str = "cubic"
) -> np.ndarray:
    """f(v) of the module docstring (a defaults to ``b_-1``; ``b_0`` left out)."""
    a = beta[..., 0] if a is None else a
    f = a / v + beta[..., 2] * v + beta[..., 3] * v * v
    b3 = beta[..., 4]
    return f + b3 * tail_term(v + wind, tail_basis) if b3.any() else f  # b_3 = 0 outside the tail regime


def unit_energy(beta: np.ndarray, v: np.ndarray, wind: np.ndarray, tail_basis: str = "cubic") -> np.ndarray:
    """E(v) of eq (10) per unit distance, J."""
    return unit_objective(beta, v, wind, None, tail_basis) + beta[..., 1]


def _fprime(a, b1, b2, b3, w, v):
    return -a / (v * v) + b1 + 2.0 * b2 * v + 3.0 * b3 * (v + w) ** 2


def _fsecond(a, b2, b3, w, v):
    return 2.0 * a / v**3 + 2.0 * b2 + 6.0 * b3 * (v + w)


def _convex_min(a, b1, b2, b3, w, lo, hi, iters: int = 60) -> np.ndarray:
    """Minimiser of a convex f on [lo, hi]: root of f' (safeguarded Newton) or a bound."""
    glo = _fprime(a, b1, b2, b3, w, lo)
    ghi = _fprime(a, b1, b2, b3, w, hi)
    v = np.where(glo >= 0.0, lo, np.where(ghi <= 0.0, hi, 0.5 * (lo + hi)))
    todo = np.flatnonzero((glo < 0.0) & (ghi > 0.0))
    if todo.size == 0:
        return v
    a, b1, b2, b3, w = a[todo], b1[todo], b2[todo], b3[todo], w[todo]
    left, right = lo[todo].copy(), hi[todo].copy()
    x = v[todo]
    for _ in range(iters):
        g = _fprime(a, b1, b2, b3, w, x)
        neg = g < 0.0
        left = np.where(neg, x, left)
        right = np.where(neg, right, x)
        step = x - g / _fsecond(a, b2, b3, w, x)
        inside = (step > left) & (step < right)
        x_new = np.where(inside, step, 0.5 * (left + right))
        done = np.abs(x_new - x) <= 1e-12 * right
        x = x_new
        if done.all():
            break
    v[todo] = x
    return v


def _cubic_min(a, b1, b2, lo, hi) -> np.ndarray:
    """Minimiser on [lo, hi] of a / v + b_1 v + b_2 v^2 with a > 0, b_2 > 0 (the main regime, b_3 = 0).

    f is convex on v > 0 and f'(v) = 0 is the cubic 2 b_2 v^3 + b_1 v^2 - a = 0,
    which has exactly one positive root (g(0) = -a < 0, g has at most one turning
    point for v > 0).  Closed form (Cardano / trigonometric) plus two Newton
    polishing steps, then clipped to the bounds: exact, no iteration count.
    """
    g_lo = (2.0 * b2 * lo + b1) * lo * lo - a  # g = v^2 f'(v): same sign as f'
    g_hi = (2.0 * b2 * hi + b1) * hi * hi - a
    v = np.where(g_hi <= 0.0, hi, lo)  # bounds first: only interior optima need the cubic
    inner = np.flatnonzero((g_lo < 0.0) & (g_hi > 0.0))
    if inner.size:
        v[inner] = np.clip(_cubic_root(a[inner], b1[inner], b2[inner]), lo[inner], hi[inner])
    return v


def _cubic_root(a, b1, b2) -> np.ndarray:
    """The positive root of 2 b_2 v^3 + b_1 v^2 - a = 0 (a, b_2 > 0)."""
    p2 = b1 / (2.0 * b2)  # v^3 + p2 v^2 + q = 0
    q = -a / (2.0 * b2)
    pp = -p2 * p2 / 3.0  # depressed: t^3 + pp t + qq = 0, v = t - p2 / 3
    qq = 2.0 * p2**3 / 27.0 + q
    disc = qq * qq / 4.0 + pp**3 / 27.0
    sq = np.sqrt(np.maximum(disc, 0.0))
    one = np.cbrt(-qq / 2.0 + sq) + np.cbrt(-qq / 2.0 - sq)
    r = np.sqrt(np.maximum(-pp / 3.0, 0.0))
    arg = np.clip(np.divide(-qq / 2.0, r**3, out=np.zeros_like(r), where=r > 0), -1.0, 1.0)
    three = 2.0 * r * np.cos(np.arccos(arg) / 3.0)  # the largest of three real roots
    v = np.maximum(np.where(disc > 0.0, one, three) - p2 / 3.0, 1e-9)
    for _ in range(2):  # Newton polish on g(v) = 2 b2 v^3 + b1 v^2 - a
        v = v - (2.0 * b2 * v**3 + b1 * v * v - a) / (6.0 * b2 * v * v + 2.0 * b1 * v)
    return v


def _real_roots_in(coeffs: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Real roots in (lo, hi) of polynomials (k, 5) (highest power first); NaN-padded (k, 4)."""
    k = coeffs.shape[0]
    out = np.full((k, 4), np.nan)
    scale = np.max(np.abs(coeffs), axis=1, keepdims=True)
    c = coeffs / np.where(scale > 0, scale, 1.0)
    lead = np.argmax(np.abs(c) > 1e-14, axis=1)  # index of the leading nonzero coefficient
    for start in range(4):  # degree 4 - start
        rows = np.flatnonzero((lead == start) & (np.abs(c[:, start]) > 1e-14))
        deg = 4 - start
        if rows.size == 0 or deg == 0:
            continue
        p = c[rows, start:] / c[rows, start : start + 1]
        comp = np.zeros((rows.size, deg, deg))
        comp[:, 0, :] = -p[:, 1:]
        if deg > 1:
            comp[:, np.arange(1, deg), np.arange(deg - 1)] = 1.0
        r = np.linalg.eigvals(comp)
        real = np.abs(r.imag) <= 1e-7 * np.maximum(1.0, np.abs(r.real))
        rr = np.where(real, r.real, np.nan)
        ok = (rr > lo[rows, None]) & (rr < hi[rows, None])
        out[rows, :deg] = np.where(ok, rr, np.nan)
    return out


def _signed_square_speed(beta, wind, lo, hi, time_price_unit) -> np.ndarray:
    """Optimal speed with the tail term ``b_3 v_r|v_r|``: best of the two pieces v + w >= 0 and <= 0.

    On each piece the term is +-b_3 (v + w)^2, i.e. a shift of b_1 and b_2, so
    each piece is a cubic-free problem for :func:`optimal_speed`.
    """
    b3 = beta[:, 4]
    best_v = np.full(lo.shape, np.nan)
    best_f = np.full(lo.shape, np.inf)
    a = beta[:, 0] + time_price_unit
    for sign, plo, phi in ((1.0, np.maximum(lo, -wind), hi), (-1.0, lo, np.minimum(hi, -wind))):
        ok = plo <= phi
        if not ok.any():
            continue
        pb = beta.copy()
        pb[:, 2] += sign * 2.0 * b3 * wind
        pb[:, 3] += sign * b3
        pb[:, 4] = 0.0
        v = np.where(
            ok, optimal_speed(pb, wind, np.where(ok, plo, lo), np.where(ok, phi, hi), time_price_unit), np.nan
        )
        f = np.where(ok, unit_objective(beta, np.where(ok, v, 1.0), wind, a, "signed-square"), np.inf)
        better = f < best_f
        best_v, best_f = np.where(better, v, best_v), np.where(better, f, best_f)
    return best_v


def optimal_speed(
    beta: np.ndarray,
    wind: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    time_price_unit: float | np.ndarray = 0.0,
    tail_basis: str = "cubic",
) -> np.ndarray:
    """argmin over v in [lo, hi] of E(v) + time_price_unit / v, per edge.

    Parameters
    ----------
    beta : (n, 5) coefficients ``[b_-1, b_0, b_1, b_2, b_3]`` (eq 12) per edge
    wind : (n,) headwind w, m/s
    lo, hi : (n,) speed bounds, m/s, 0 < lo <= hi
    time_price_unit : mu * d_u (J m / s): a time price mu in J/s per unit distance

    Returns
    -------
    (n,) optimal speeds, m/s
    """
    if tail_basis != "cubic" and np.any(beta[:, 4] != 0.0):
        tail_term(1.0, tail_basis)  # validates the name
        tp = np.broadcast_to(np.asarray(time_price_unit, dtype=float), lo.shape)
        sq = beta[:, 4] != 0.0
        v = np.empty(lo.shape)
        for sel, fn in ((~sq, optimal_speed), (sq, _signed_square_speed)):
            if sel.any():
                v[sel] = fn(beta[sel], wind[sel], lo[sel], hi[sel], tp[sel])
        return v
    a = beta[:, 0] + time_price_unit
    b1, b2, b3 = beta[:, 2], beta[:, 3], beta[:, 4]
    a = np.broadcast_to(a, lo.shape)
    quad = (b3 == 0.0) & (a > 0.0) & (b2 > 0.0)
    if quad.all():  # the main regime with physics-like coefficients: closed form
        return _cubic_min(a, b1, b2, lo, hi)
    if quad.any():
        v = np.empty_like(lo, dtype=float)
        v[quad] = _cubic_min(a[quad], b1[quad], b2[quad], lo[quad], hi[quad])
        rest = ~quad
        v[rest] = optimal_speed(
            beta[rest],
            wind[rest],
            lo[rest],
            hi[rest],
            np.broadcast_to(time_price_unit, lo.shape)[rest],
            tail_basis,
        )
        return v
    f2_lo = np.where(a >= 0.0, 2.0 * a / hi**3, 2.0 * a / lo**3) + 2.0 * b2
    f2_lo = f2_lo + 6.0 * np.minimum(b3 * (lo + wind), b3 * (hi + wind))
    convex = f2_lo > 0.0
    v = np.empty_like(lo, dtype=float)
    cv = np.flatnonzero(convex)
    if cv.size:
        v[cv] = _convex_min(a[cv], b1[cv], b2[cv], b3[cv], wind[cv], lo[cv], hi[cv])
    nc = np.flatnonzero(~convex)
    if nc.size:
        w = wind[nc]
        coeffs = np.stack(
            [
                3.0 * b3[nc],
                2.0 * b2[nc] + 6.0 * b3[nc] * w,
                b1[nc] + 3.0 * b3[nc] * w * w,
                np.zeros(nc.size),
                -a[nc],
            ],
            axis=1,
        )
        cand = np.concatenate([lo[nc, None], hi[nc, None], _real_roots_in(coeffs, lo[nc], hi[nc])], axis=1)
        sub = beta[nc][:, None, :]
        vals = unit_objective(sub, np.where(np.isnan(cand), 1.0, cand), w[:, None], a[nc, None])
        vals = np.where(np.isnan(cand), np.inf, vals)
        v[nc] = cand[np.arange(nc.size), np.argmin(vals, axis=1)]
    return v
