"""Measurement noise of a segment's energy: fixed relative (the old 1 %) or learnt online, robust to outliers.

The online estimators weight each segment by its measurement variance ``r``
(J^2 of the unit-distance energy).  Both models here scale a *relative*
standard deviation ``sigma`` by the magnitude of the prediction (with a floor
for near-zero energies downhill)::

    s = max(|E_pred|, floor_j),        r = (sigma s)^2                       (N1)

(the adaptive model inflates ``r`` while ``sigma`` is still uncertain, N7).
For a trace-integrated segment the adaptive model scales by its *gross*
energy instead, ``s = max(sum |E_interval|, floor_j)`` (``Segment.gross_j``):
on a real drive the scatter of a segment grows with the energy through the
battery either way -- a segment that accelerates and brakes back to the same
speed has a small net energy and a large error -- so a relative noise on the
net would call every stop-and-go segment an outlier and every cruise exact
(on the BMW i3 drives the learnt sigma is 0.47 on the net, 0.08 on the gross).

``fixed`` (``NoiseConfig(model="fixed")``)
    ``sigma = rel`` for ever (the library's old default, 1 %).

``adaptive`` (default with the ``imm`` estimator)
    ``sigma`` is learnt from the segments by an expectation-maximisation
    (EM) step per segment, each weighted by a Student-t factor so that
    outliers do not drag the estimate.  With the relative innovation
    ``z = (y - E_pred) / s`` and the prediction's own relative variance
    ``h = var(E_pred) / s^2`` (parameter uncertainty)::

        S = h + sigma^2                                                     (N2)
        w = min(1, (nu + 1) / (nu + z^2 / S))         Student-t weight      (N3)
        u = w (z^2 sigma^4 / S^2 + h sigma^2 / S) / kappa(nu)               (N4)
        n <- g n + 1,   m <- g m + u                   after an accepted update (N5)
        sigma^2 = clip(m / n, min_rel^2, max_rel^2)                          (N6)

    ``z sigma^2 / S`` and ``h sigma^2 / S`` are the posterior residual of the
    segment and the posterior variance of the prediction (a scalar Kalman
    update with ``r = sigma^2 s^2``), so ``u`` is the expected squared noise
    given the data -- the E-step; (N6) is the M-step.  A segment whose
    prediction is still uncertain (``h >> sigma^2``: the first segments, or
    just after a change) leaves ``sigma`` where it is instead of being read as
    noise; an innovation-matching estimate (``z^2 - h``) subtracts the
    estimator's own, mode-dependent ``h`` and collapsed to ``min_rel``
    whenever the IMM entered its change mode.  The weight (N3) (the E-step of
    a Student-t noise, capped at 1 so no segment counts more than a Gaussian
    one) bounds an outlier's contribution to about ``(nu + 1) S``;
    ``kappa(nu) = E[w z^2]`` for standard Gaussian ``z`` (0.77 for ``nu = 4``)
    makes the first term consistent for Gaussian noise; the second term's own
    constant would be ``E[w]`` (0.94), so while ``h`` is large the estimate
    reads high, by up to 0.94 / 0.77 = 1.22 (the learnt sigma 1.24x the true
    one at ``h = sigma^2``).  Kept: the estimators are tuned with it, and
    ``E[w]`` there made the built-in scenarios and the real drives' segment
    coverage slightly worse (fig6 0.093 -> 0.099 %, i3 89.0 -> 87.0 %).  The statistics start
    at ``n = prior_segments`` pseudo-segments of ``initial_rel`` -- a cautious
    5 % -- so the first segments of a first trip move the model gently while
    the real scatter is being learnt; ``g = 1 - 1/memory_segments`` forgets
    slowly.  The update itself uses::

        r = sigma^2 s^2 n / (n - 2)          (3 sigma^2 s^2 while n <= 3)        (N7)

    the variance of the noise when its scale is itself estimated from ``n``
    effective segments (a Student-t with ``n`` degrees of freedom): the first
    segments of a first trip, when ``sigma`` is least known, move the model
    least, and the factor fades to 1 as segments accumulate (1.004 at the
    default memory).  Outliers in the update are the estimator's business
    (the ``imm`` kind's Student-t modes).

A :class:`~gbe_filters.filters.online.OnlineModel` holds one noise model (the noise is
a property of the vehicle's telemetry, not of the wind regime);
``OnlineConfig(noise_model="auto" | "adaptive" | "fixed")`` picks it, and its state is part of
``OnlineModel.state_dict()``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from gbe_filters.errors import EstimatorStateError, InputError

NOISE_MODELS = ("adaptive", "fixed")
DEFAULT_NOISE_REL = 0.01
"""Fixed model: relative noise (1 sigma) of one segment's energy."""
DEFAULT_NOISE_FLOOR_J = 20e3
"""Floor (J per unit distance) of the energy the relative noise applies to (near-zero energies downhill)."""
STATE_VERSION = 1

STRUCTURE_PRIOR_REL = 0.05
"""Prior relative std of the trip-level structure term (:func:`trip_structure_rel2`): what no log carries but acts
on a whole trip, root-sum-square of a budget made from physics, not from the shared drives -- an unlogged
passenger (+-75 kg on ~1,500 kg, on the ~60 % of traction energy that scales with mass: +-3 %), the along-track
wind at car height (~1-1.5 m/s rms, turns averaging part of it: +-3 % of a mixed trip), tyre pressure (+-0.3 bar:
+-5 % rolling, +-1.3 %) and a wet road (+10-20 % rolling: +-2 %): 4.9 %, rounded to 5 %."""
STRUCTURE_PRIOR_TRIPS = 2
"""Weight of :data:`STRUCTURE_PRIOR_REL` in trips: weakly informative, the trips' own estimate dominates after a
few (its share is 2 / (2 + n))."""


def _num(name: str, x: Any, lo: float, lo_open: bool = True, optional: bool = False) -> float | None:
    if x is None and optional:
        return None
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {x!r}") from None
    if not (math.isfinite(v) and (v > lo if lo_open else v >= lo)):
        raise InputError(f"{name} must be finite and {'>' if lo_open else '>='} {lo:g}, got {x!r}")
    return v


@dataclass(frozen=True, kw_only=True)
class NoiseConfig:
    """Settings of the segment noise model (validated on construction).

    Attributes
    ----------
    model : {"adaptive", "fixed"}
        Learnt online (default) or fixed.
    rel : float
        ``fixed``: the relative standard deviation (0.01).
    floor_j : float
        Floor of the energy the relative noise applies to (J per unit distance).
    initial_rel : float
        ``adaptive``: the starting guess of ``sigma`` (0.05).
    prior_segments : float
        ``adaptive``: weight of the starting guess, in segments (3).
    memory_segments : float
        ``adaptive``: effective memory of the estimate, in accepted segments (500).
    dof : float or None
        ``adaptive``: Student-t degrees of freedom of the outlier weighting (4); None: no weighting.
    min_rel, max_rel : float
        ``adaptive``: bounds of ``sigma`` (0.1 % and 100 %).
    """

    model: str = "adaptive"
    rel: float = DEFAULT_NOISE_REL
    floor_j: float = DEFAULT_NOISE_FLOOR_J
    initial_rel: float = 0.05
    prior_segments: float = 3.0
    memory_segments: float = 500.0
    dof: float | None = 4.0
    min_rel: float = 1e-3
    max_rel: float = 1.0

    def __post_init__(self) -> None:
        if self.model not in NOISE_MODELS:
            raise InputError(f"unknown noise model {self.model!r} (use one of {', '.join(NOISE_MODELS)})")
        for k in ("rel", "initial_rel", "prior_segments", "min_rel", "max_rel"):
            object.__setattr__(self, k, _num(k, getattr(self, k), 0.0))
        object.__setattr__(self, "floor_j", _num("floor_j", self.floor_j, 0.0, lo_open=False))
        object.__setattr__(
            self, "memory_segments", _num("memory_segments", self.memory_segments, 1.0, lo_open=False)
        )
        object.__setattr__(self, "dof", _num("dof", self.dof, 0.0, optional=True))
        if not self.min_rel <= self.initial_rel <= self.max_rel:
            raise InputError(
                f"need min_rel <= initial_rel <= max_rel, got {self.min_rel}, {self.initial_rel}, "
                f"{self.max_rel}"
            )

    def build(self) -> SegmentNoise:
        """A fresh noise model of these settings."""
        return AdaptiveNoise(self) if self.model == "adaptive" else FixedNoise(self)


def trip_structure_rel2(trips: int, sum_excess: float, sum_g2: float) -> float:
    """The trip-level model-structure variance, relative (``sigma_s^2`` of a trip's gross energy), from ``trips`` trips.

    An error shared along a whole trip (wind, payload, tyres, a wet road, the driver) is neither parameter
    uncertainty nor independent segment noise.  It acts on the energy each stretch of road takes or gives
    back, so its std is ``sigma_s G`` with G the trip's gross energy (the sum of its segments' absolute
    predictions; the net energy where the trip does not go up and down): a hilly trip of near-zero net energy
    carries it too.  Over the ``n`` finished trips predicted ahead
    ``s_hat^2 = sum max((P - M)^2 - var, 0) / sum G^2`` (``sum_excess`` and ``sum_g2``: P a trip's ahead
    prediction, var its parameter, noise and sampling variance, M measured): energy-weighted, so that a short
    trip cannot dominate it.  It is pooled with a prior of
    :data:`STRUCTURE_PRIOR_TRIPS` pseudo-trips at :data:`STRUCTURE_PRIOR_REL` (the conjugate scaled-inverse-chi^2
    update), ``sigma_s^2 = (nu0 s0^2 + n s_hat^2) / (nu0 + n)``, so that a model that has seen no trip does not
    claim that nothing is shared along one.  The next trip's error is predicted from an estimate, not from the
    true ``sigma_s``: its predictive distribution is a Student-t with ``nu = nu0 + n`` degrees of freedom, whose
    variance is ``sigma_s^2 nu / (nu - 2)`` (3 ``sigma_s^2`` while ``nu <= 3``) -- the inflation the segment
    noise uses (N7); it fades as trips accumulate (19/17 = 1.12 after 17).  With no trip: ``3 s0^2``.
    """
    n = int(trips)
    s2 = float(sum_excess) / float(sum_g2) if n > 0 and sum_g2 > 0 else 0.0
    nu = STRUCTURE_PRIOR_TRIPS + n
    s2 = (STRUCTURE_PRIOR_TRIPS * STRUCTURE_PRIOR_REL**2 + n * s2) / nu
    return s2 * (nu / (nu - 2.0) if nu > 3 else 3.0)


SEGMENT_CORRELATION_LAGS = 3
"""Lags (in segments) over which consecutive segments' errors are taken as correlated in a trip's or a route's
variance (:func:`segment_correlation`): Newey & West's rule of thumb for the bandwidth of a sum's variance,
``floor(4 (n / 100)^(2/9))``, is 3 for trips of 28-99 segments of 500 m (the BMW i3 drives' 37 on average; 2 for
the Leaf's 23, whose lag-3 correlation is 0 anyway)."""


def segment_correlation(sums: list[float], pairs: list[int]) -> list[float]:
    """The autocorrelation ``rho_k`` (k = 1 .. :data:`SEGMENT_CORRELATION_LAGS`) of normalised innovations within trips.

    ``sums[k]`` is the sum of ``z_i z_(i-k)`` over the ``pairs[k]`` pairs of segments k apart in one trip (``sums[0]``,
    ``pairs[0]``: of ``z_i^2``), ``z`` the innovation over its predictive std.  A Kalman filter's innovations are
    white when its model is right; an error that spans neighbouring segments (a grade estimate's drift, a queue, a
    gust) correlates them, and then a trip's measured energy varies more than the sum of its segments' variances:
    ``sum_i sigma_i^2 + 2 sum_k rho_k sum_i sigma_i sigma_(i-k)``.  ``rho_k = (sums[k] / pairs[k]) / (sums[0] /
    pairs[0])``, clipped to [0, 0.99] (only the positive part is used: the variance can only grow, and stays > 0);
    0 without pairs.
    """
    out = []
    if len(sums) < 1 or len(pairs) < 1 or pairs[0] <= 0 or not sums[0] > 0:
        return [0.0] * SEGMENT_CORRELATION_LAGS
    var0 = sums[0] / pairs[0]
    for k in range(1, SEGMENT_CORRELATION_LAGS + 1):
        rho = (sums[k] / pairs[k]) / var0 if k < len(sums) and k < len(pairs) and pairs[k] > 0 else 0.0
        out.append(min(max(float(rho), 0.0), 0.99) if math.isfinite(rho) else 0.0)
    return out


def correlated_sum_factor(rho: list[float], n_segments: float) -> float:
    """Variance of a sum of ``n`` equal segment errors with lag correlations ``rho`` over ``n`` times one's.

    ``1 + 2 sum_k rho_k (1 - k / n)`` for k < n (:func:`segment_correlation`); 1 for one segment or no correlation.
    """
    n = float(n_segments)
    f = 1.0
    for k, r in enumerate(rho, start=1):
        if k < n:
            f += 2.0 * float(r) * (1.0 - k / n)
    return f


def consistency(dof: float | None) -> float:
    """``kappa(nu) = E[min(1, (nu + 1) / (nu + z^2)) z^2]`` for standard Gaussian ``z`` (1 without weighting)."""
    if dof is None:
        return 1.0
    z = np.linspace(-12.0, 12.0, 24001)
    t = z * z
    f = np.minimum(1.0, (dof + 1.0) / (dof + t)) * t * np.exp(-0.5 * t) / math.sqrt(2.0 * math.pi)
    return float(np.sum(0.5 * (f[1:] + f[:-1])) * (z[1] - z[0]))


class SegmentNoise:
    """Interface of the noise models: ``variance`` before an update, ``observe`` after an accepted one."""

    config: NoiseConfig

    def __init__(self, config: NoiseConfig) -> None:
        self.config = config

    def scale(self, predicted_unit_j: float, gross_unit_j: float = math.nan) -> float:
        """``s = max(|E_pred|, floor_j)`` (N1); the fixed model ignores ``gross_unit_j``."""
        return max(abs(predicted_unit_j), self.config.floor_j)

    @property
    def rel(self) -> float:
        """The current relative standard deviation ``sigma``."""
        raise NotImplementedError

    def variance(
        self,
        predicted_unit_j: float,
        predicted_var: float = math.nan,
        measured_unit_j: float = math.nan,
        gross_unit_j: float = math.nan,
    ) -> float:
        """Measurement variance (J^2) of the update from a segment predicted at ``predicted_unit_j``.

        ``gross_unit_j``: the segment's gross energy (trace-integrated segments; NaN: none).
        """
        raise NotImplementedError

    def observe(
        self,
        predicted_unit_j: float,
        predicted_var: float,
        measured_unit_j: float,
        gross_unit_j: float = math.nan,
    ) -> None:
        """Learn from a segment whose update was accepted (prediction made before that update)."""

    def stats(self) -> dict[str, Any]:
        return {"model": self.config.model, "rel": self.rel}

    def state_dict(self) -> dict[str, Any]:
        return {"version": STATE_VERSION, "config": asdict(self.config)}

    @staticmethod
    def from_state_dict(d: Any) -> SegmentNoise:
        """Restore a noise model saved by :meth:`state_dict` (raises :class:`~gbe_filters.errors.EstimatorStateError`)."""
        if not isinstance(d, dict) or d.get("version") != STATE_VERSION:
            raise EstimatorStateError("not a noise-model state of this version")
        try:
            obj = NoiseConfig(**d["config"]).build()
            obj._load(d)
        except (KeyError, TypeError, ValueError, InputError) as exc:
            raise EstimatorStateError(f"malformed noise-model state ({type(exc).__name__}: {exc})") from None
        return obj

    def _load(self, d: dict[str, Any]) -> None:
        pass


class FixedNoise(SegmentNoise):
    """``sigma = rel`` (N1): the library's former fixed 1 %."""

    @property
    def rel(self) -> float:
        return self.config.rel

    def variance(
        self,
        predicted_unit_j: float,
        predicted_var: float = math.nan,
        measured_unit_j: float = math.nan,
        gross_unit_j: float = math.nan,
    ) -> float:
        return (self.config.rel * self.scale(predicted_unit_j)) ** 2


class AdaptiveNoise(SegmentNoise):
    """``sigma`` learnt by a Student-t-weighted EM step per segment (N2)-(N7); see the module docstring."""

    def __init__(self, config: NoiseConfig) -> None:
        super().__init__(config)
        self._n = config.prior_segments  # effective number of segments (N5)
        self._m = config.prior_segments * config.initial_rel**2  # sum of expected squared noises (N5)
        self._g = 1.0 - 1.0 / config.memory_segments
        self._lo2, self._hi2 = config.min_rel**2, config.max_rel**2
        self._sig2 = config.initial_rel**2
        self._kappa = consistency(config.dof)
        self.n_observed = 0
        self.n_downweighted = 0

    @property
    def rel(self) -> float:
        return math.sqrt(self._sig2)

    def scale(self, predicted_unit_j: float, gross_unit_j: float = math.nan) -> float:
        """``s = max(|E_pred|, floor_j)`` (N1), or ``max(gross, floor_j)`` for a trace-integrated segment."""
        g = float(gross_unit_j)
        return max(g if math.isfinite(g) and g > 0.0 else abs(predicted_unit_j), self.config.floor_j)

    def _terms(
        self, pred: float, pvar: float, y: float, gross: float = math.nan
    ) -> tuple[float, float, float, float]:
        """(s, z^2, h, w) of one segment (N1)-(N3)."""
        s = self.scale(pred, gross)
        z = float(y - pred) / s
        z2 = z * z if math.isfinite(z) else 0.0
        h = pvar / (s * s) if pvar >= 0.0 and math.isfinite(pvar) else 0.0
        dof = self.config.dof
        w = 1.0
        if dof is not None:
            w = min(1.0, (dof + 1.0) / (dof + z2 / (h + self._sig2)))  # (N3)
        return s, z2, h, w

    def variance(
        self,
        predicted_unit_j: float,
        predicted_var: float = math.nan,
        measured_unit_j: float = math.nan,
        gross_unit_j: float = math.nan,
    ) -> float:
        s = self.scale(predicted_unit_j, gross_unit_j)
        n = self._n
        return self._sig2 * s * s * (n / (n - 2.0) if n > 3.0 else 3.0)  # (N7)

    def observe(
        self,
        predicted_unit_j: float,
        predicted_var: float,
        measured_unit_j: float,
        gross_unit_j: float = math.nan,
    ) -> None:
        _, z2, h, w = self._terms(predicted_unit_j, predicted_var, measured_unit_j, gross_unit_j)
        sig2 = self._sig2
        S = h + sig2  # (N2)
        u = w * (z2 * sig2 * sig2 / (S * S) + h * sig2 / S) / self._kappa  # E-step (N4)
        g = self._g
        self._n = g * self._n + 1.0  # (N5)
        self._m = g * self._m + u
        self._sig2 = min(max(self._m / self._n, self._lo2), self._hi2)  # M-step (N6)
        self.n_observed += 1
        self.n_downweighted += int(w < 1.0)

    def stats(self) -> dict[str, Any]:
        return {
            "model": "adaptive",
            "rel": self.rel,
            "n_observed": self.n_observed,
            "n_downweighted": self.n_downweighted,
        }

    def state_dict(self) -> dict[str, Any]:
        return {
            **super().state_dict(),
            "n": self._n,
            "m": self._m,
            "sig2": self._sig2,
            "n_observed": self.n_observed,
            "n_downweighted": self.n_downweighted,
        }

    def _load(self, d: dict[str, Any]) -> None:
        n, m, sig2 = float(d["n"]), float(d["m"]), float(d["sig2"])
        if not (n > 0 and math.isfinite(n) and math.isfinite(m) and self._lo2 <= sig2 <= self._hi2):
            raise ValueError("statistics out of range")
        self._n, self._m, self._sig2 = n, m, sig2
        self.n_observed = int(d["n_observed"])
        self.n_downweighted = int(d["n_downweighted"])


__all__ = [
    "DEFAULT_NOISE_FLOOR_J",
    "DEFAULT_NOISE_REL",
    "NOISE_MODELS",
    "AdaptiveNoise",
    "FixedNoise",
    "NoiseConfig",
    "SegmentNoise",
]
