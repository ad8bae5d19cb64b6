"""Junction elevations -> per-edge grade, with the OSM spikes taken out.

Why junction elevations, and why only them
------------------------------------------
The grade enters the grey-box model only through ``m b_03 sin(theta)`` in b_0
(eq 12), and it does not change the energy-optimal speed (b_0 is constant in
v).  Over an edge of length L the gravity energy is therefore
``m b_03 sin(theta) L / d_u``; with ``sin(theta) = dz / L`` it equals
``m b_03 dz / d_u`` whatever the profile inside the edge (the 3-D shape's
interior points cancel out of this linear term).  So the model is fed
``dz / L`` with ``dz = z(to junction) - z(from junction)``
(:attr:`Network.grade_sine <gbe_filters.router.network.Network.grade_sine>`):
along any route the gravity terms telescope to ``m b_03 (z_end - z_start) / d_u``,
which makes the elevation potentials of :mod:`.search` exact, and energy is
conserved around closed loops.  SUMO edge lengths stop short of the junction
areas, so on a very short edge ``dz / L`` can exceed 1: it is still the exact
gravity work of that edge (the junction's rise is booked on it), not an angle.

Spikes
------
Elevations built by ``netconvert --osm.elevation`` from a terrain model have
artefacts (the Monaco net has edge grades up to +-91 %: junctions on bridges
and in tunnels get the terrain height).  :func:`condition_elevation` works on
the junction elevations (so the result stays path-consistent), with the
junction-centre-to-centre distance as each edge's run:

1. *de-spike*: a junction with at least two neighbours, all reached over
   edges steeper than ``max_grade``, that lies above (or below) all of them is
   replaced by the median of its neighbours' elevations;
2. *limit*: the remaining edges steeper than ``max_grade`` are relaxed by
   averaged projections (each violating edge moves its two junctions towards
   each other by half the excess; corrections at a junction are averaged) until
   no edge exceeds ``max_grade`` by more than ``tol_m`` metres of rise.

Nothing is clipped per edge (that would break the telescoping).  On Monaco
(largest SCC, ``max_grade`` 15 %) this de-spikes 1 junction, changes the grade of
753 of 2771 edges and moves no junction by more than 20 m.

Grades beyond Table IV's +-4 deg are used as they are, not clamped for the
model lookup: the model is linear in ``sin(theta)``, and for a
physics-consistent b_03 (= g d_u) that term is the exact gravity work, so it
extrapolates correctly, while clamping would violate energy conservation
along routes.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

DEFAULT_MAX_GRADE = 0.15
"""Steepest grade kept (rise/run, 15 % ~ 8.5 deg); steeper OSM edges are artefacts."""


@dataclass(frozen=True)
class ElevationReport:
    """What :func:`condition_elevation` changed."""

    has_elevation: bool
    max_grade: float
    spikes_removed: int
    edges_changed: int
    raw_max_abs_grade: float
    final_max_abs_grade: float
    max_junction_shift_m: float
    iterations: int

    def to_dict(self) -> dict:
        return asdict(self)


def edge_grade_deg(z: np.ndarray, tail: np.ndarray, head: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Grade in degrees of each edge, ``asin(dz / L)`` (see the module docstring)."""
    s = (z[head] - z[tail]) / length
    return np.rad2deg(np.arcsin(np.clip(s, -1.0, 1.0)))


def _undirected(
    a: np.ndarray, b: np.ndarray, length: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One segment per junction pair (shortest span), self-loops removed."""
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    keep = lo != hi
    lo, hi, length = lo[keep], hi[keep], length[keep]
    order = np.lexsort((length, hi, lo))
    lo, hi, length = lo[order], hi[order], length[order]
    first = np.r_[True, (lo[1:] != lo[:-1]) | (hi[1:] != hi[:-1])]
    return lo[first], hi[first], length[first]


def _neighbour_median(z: np.ndarray, node: int, a: np.ndarray, b: np.ndarray) -> float:
    nb = np.concatenate([b[a == node], a[b == node]])
    return float(np.median(z[nb]))


def _despike(z: np.ndarray, a: np.ndarray, b: np.ndarray, length: np.ndarray, max_grade: float) -> int:
    """Replace isolated spike junctions by their neighbours' median (in place); return the count."""
    n = z.shape[0]
    removed = 0
    for _ in range(3):
        g = (z[b] - z[a]) / length  # rise from a to b
        steep = np.abs(g) > max_grade
        deg = np.bincount(a, minlength=n) + np.bincount(b, minlength=n)
        # node "above" a neighbour over a steep edge: a above when g < 0, b above when g > 0
        above = np.bincount(a, weights=steep & (g < 0), minlength=n) + np.bincount(
            b, weights=steep & (g > 0), minlength=n
        )
        below = np.bincount(a, weights=steep & (g > 0), minlength=n) + np.bincount(
            b, weights=steep & (g < 0), minlength=n
        )
        spikes = np.flatnonzero((deg >= 2) & ((above == deg) | (below == deg)))
        if spikes.size == 0:
            break
        new = [_neighbour_median(z, int(k), a, b) for k in spikes]
        z[spikes] = new
        removed += int(spikes.size)
    return removed


def condition_elevation(
    node_z: np.ndarray,
    tail: np.ndarray,
    head: np.ndarray,
    span_m: np.ndarray,
    max_grade: float = DEFAULT_MAX_GRADE,
    tol_m: float = 1e-4,
    max_iter: int = 5000,
) -> tuple[np.ndarray, ElevationReport]:
    """De-spike and grade-limit junction elevations (see the module docstring).

    Parameters
    ----------
    node_z : (n_nodes,) raw junction elevations, m
    tail, head : (n_edges,) junction index at the start / end of each edge
    span_m : (n_edges,) run of each edge, m (> 0): junction centre to centre
    max_grade : steepest ``|dz / L|`` kept
    tol_m : allowed excess rise per edge at convergence, m

    Returns
    -------
    z : conditioned junction elevations
    report : :class:`ElevationReport`
    """
    z = np.array(node_z, dtype=float)
    ta, hb = np.asarray(tail, dtype=np.int64), np.asarray(head, dtype=np.int64)
    span = np.asarray(span_m, dtype=float)
    raw_g = np.abs(z[hb] - z[ta]) / span
    has_z = bool(np.any(z != z.flat[0])) if z.size else False
    if not has_z or ta.size == 0:
        rep = ElevationReport(
            has_z, max_grade, 0, 0, float(raw_g.max(initial=0.0)), float(raw_g.max(initial=0.0)), 0.0, 0
        )
        return z, rep
    z0 = z.copy()
    a, b, length = _undirected(ta, hb, span)
    spikes = _despike(z, a, b, length, max_grade)
    n = z.shape[0]
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 - reported below
        dz = z[b] - z[a]
        excess = np.abs(dz) - max_grade * length
        viol = excess > tol_m
        if not viol.any():
            break
        corr = 0.5 * excess[viol] * np.sign(dz[viol])
        av, bv = a[viol], b[viol]
        delta = np.bincount(av, weights=corr, minlength=n) - np.bincount(bv, weights=corr, minlength=n)
        cnt = np.bincount(av, minlength=n) + np.bincount(bv, minlength=n)
        z += delta / np.maximum(cnt, 1)
    final_g = np.abs(z[hb] - z[ta]) / span
    rep = ElevationReport(
        has_elevation=True,
        max_grade=float(max_grade),
        spikes_removed=spikes,
        edges_changed=int(np.count_nonzero(np.abs(final_g - raw_g) > 1e-9)),
        raw_max_abs_grade=float(raw_g.max()),
        final_max_abs_grade=float(final_g.max()),
        max_junction_shift_m=float(np.abs(z - z0).max()),
        iterations=int(it),
    )
    return z, rep
