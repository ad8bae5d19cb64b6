"""Settings the estimator kinds share, their defaults and checks (light: no numpy).

The base of :mod:`gbe_filters.filters`: the estimators (:mod:`.square_root`,
:mod:`.priors`, ...) and the registry (:mod:`.registry`) import from here, so
the registry can import the estimators without a cycle.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from gbe_filters.checks import number, optional_number
from gbe_filters.errors import InputError

if TYPE_CHECKING:  # pragma: no cover
    from gbe_filters.filters.imm import ImmSettings

DEFAULT_PRIOR_REL_STD = 0.03
"""Default prior-uncertainty term of :func:`~gbe_filters.filters.priors.prior_from_model` (3% of each sub-parameter)."""

DEFAULT_VAR_BOUND = 10.0
"""Default bound of each sub-parameter's variance, as a multiple of its prior variance."""

DEFAULT_KIND = "imm"
"""The estimator kind used when none is named (``OnlineModel``, ``--estimator``)."""

DEFAULT_FORGETTING = 0.9999
"""The paper's lambda for model updating (Section IV.A)."""

DEFAULT_SATURATION = 0.1
"""The paper's saturation: +-10% of the prior sub-parameters."""

DEFAULT_PROCESS_NOISE_REL = 1e-4
"""Random-walk std per segment of the ``kf-rw`` estimator, in prior standard deviations.

On the ``ageing`` scenario (rolling resistance +10% over 200,000 segments) it
tracks with a lag of ~7,000 segments against ~21,600 for RLS with lambda =
0.9999 (``gbe compare --scenario ageing``): forgetting gives every direction a
memory of 1/(1 - lambda) updates, the random walk adds a fixed uncertainty.
"""


def check_saturation(saturation: float | None) -> float | None:
    """The saturation fraction (>= 0, finite) or None (off): the one check of a saturation value."""
    return optional_number(saturation, "saturation", lo=0.0, must="a fraction >= 0")


@dataclass(frozen=True)
class EstimatorSettings:
    """Settings the built-in estimator kinds share (validated on construction).

    Attributes
    ----------
    forgetting : float
        lambda in (0, 1] (the paper's 0.9999); ``kf-rw`` does not forget.
    saturation : float or None
        +-fraction of the prior each sub-parameter may move (paper: 0.1); None: off.
    prior_rel_std : float or None
        Prior-uncertainty term (:func:`~gbe_filters.filters.priors.prior_from_model`).
    process_noise_rel : float
        ``kf-rw``: random-walk std per update, in prior standard deviations.
    var_bound : float or None
        Anti wind-up bound, a multiple of each prior variance; None: off.
    imm : ImmSettings or None
        Settings of the ``imm`` kind (:class:`~gbe_filters.filters.imm.ImmSettings`; None: its defaults).
        Of the settings above only ``prior_rel_std`` applies to it: the prior
        relative s.d. of each sub-parameter's own deviation around the
        group-shaped correction (None: group corrections only).
    """

    forgetting: float = DEFAULT_FORGETTING
    saturation: float | None = DEFAULT_SATURATION
    prior_rel_std: float | None = DEFAULT_PRIOR_REL_STD
    process_noise_rel: float = DEFAULT_PROCESS_NOISE_REL
    var_bound: float | None = DEFAULT_VAR_BOUND
    imm: ImmSettings | None = None

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "forgetting", number(self.forgetting, "forgetting", lo=0.0, hi=1.0, lo_open=True)
        )
        object.__setattr__(self, "saturation", check_saturation(self.saturation))
        prior = optional_number(self.prior_rel_std, "prior_rel_std", lo=0.0, must="a fraction >= 0")
        object.__setattr__(self, "prior_rel_std", prior)
        rw = number(self.process_noise_rel, "process_noise_rel", lo=0.0, must="a fraction >= 0")
        object.__setattr__(self, "process_noise_rel", rw)
        vb = optional_number(
            self.var_bound, "var_bound", lo=1.0, must="a multiple >= 1 of the prior variance"
        )
        object.__setattr__(self, "var_bound", vb)
        if self.imm is not None:
            from gbe_filters.filters.imm import ImmSettings  # numpy: only when an imm setting is given

            if not isinstance(self.imm, ImmSettings):
                raise InputError(f"imm must be ImmSettings or None, got {type(self.imm).__name__}")
