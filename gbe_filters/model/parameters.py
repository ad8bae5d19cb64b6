"""The model's parameters: the 21 sub-parameters of Table III, the wind regimes, the link corrections.

The names every other module of the model shares (:mod:`gbe_filters.model.greybox`
computes with them, :mod:`gbe_filters.model.modelfile` reads and writes them); no
numpy, so light modules can use them.
"""

from __future__ import annotations

import math

from gbe_filters.errors import InputError

UNIT_DISTANCE_M = 500.0
"""The paper's unit distance d_u (Section II.A): the model gives the energy to drive it; a segment is one."""

PARAM_NAMES: tuple[str, ...] = (
    "b_m1_1",
    "b_m1_2",
    "b_m1_3",
    "b_m1_4",
    "b_m1_5",
    "b_m1_6",
    "b0_1",
    "b0_2",
    "b0_3",
    "b0_4",
    "b0_5",
    "b0_6",
    "b1_1",
    "b1_2",
    "b1_3",
    "b2_1",
    "b2_2",
    "b2_3",
    "b2_4",
    "b2_5",
    "b3_1",
)
"""Sub-parameter names of Table III: ``b_m1_i`` is beta_{-1i}, ``b0_j`` beta_{0j} ..."""

N_PARAMS = len(PARAM_NAMES)
N_DEVICE = 6
"""The first ``N_DEVICE`` sub-parameters (``b_-1i``) are the device terms: HVAC and auxiliaries, eq (11), Table III.

They are energy the battery spends on devices; the rest is road load, which
passes the drivetrain (the regeneration link of :mod:`gbe_filters.model.regen`)."""
AIR_COLUMNS: tuple[int, ...] = tuple(
    PARAM_NAMES.index(n) for n in ("b0_5", "b0_6", "b1_2", "b1_3", "b2_3", "b2_4", "b2_5", "b3_1")
)
"""The aerodynamic sub-parameters: the drag's v^2 (``b2_3``), its wind terms and the tail's ``b3_1``.

Under a vehicle's ``"ideal-gas"`` air density law their columns of eq (12) are multiplied by
rho(T) / rho(15 C) (:func:`~gbe_filters.model.physics.air_density_ratio`), so these sub-parameters are the
drag at the reference density (our extension; the paper's air is constant)."""
REGIMES = ("main", "tail")
WIND_SWITCH_MS = -10.0
"""Winds below this use the tail (cubic) surrogate, eq (10); others b_3 = 0."""

TAIL_BASES = ("cubic", "signed-square")
"""The tail regime's extra term g(v_r): the paper's cubic (x + w)^3, or a signed square (:func:`~gbe_filters.model.greybox.tail_term`)."""

LINK_SCALE_RANGE = (0.1, 10.0)
"""Accepted values of a learnt link scale."""
LINK_BASE_RANGE_W = (-5000.0, 20000.0)
"""Accepted values of a learnt base power (W)."""
DEFAULT_LINK = {"kinetic_scale": 1.0, "regen_scale": 1.0, "base_w": 0.0}
"""The link corrections of a model nobody updated."""


def check_link(link: dict[str, float] | None) -> dict[str, float]:
    """The link corrections checked, missing ones at :data:`DEFAULT_LINK` (raises InputError)."""
    out = dict(DEFAULT_LINK)
    if link is None:
        return out
    if not isinstance(link, dict):
        raise InputError(f"link must be a mapping with keys among {', '.join(out)}")
    if set(link) - set(out):
        raise InputError(f"link: unknown key {sorted(set(link) - set(out))[0]!r} (keys: {', '.join(out)})")
    for k, v in link.items():
        lo, hi = LINK_BASE_RANGE_W if k == "base_w" else LINK_SCALE_RANGE
        x = float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan
        if not lo <= x <= hi:
            raise InputError(f"link {k} must be a number in [{lo:g}, {hi:g}], got {v!r}")
        out[k] = x
    return out


RANGE_REL_TOL = 1e-9
"""Relative tolerance of a range bound: a mean of values on the bound (1000 kg averaged to
999.9999999964 kg over a segment) is inside."""


def range_tol(lo: float, hi: float) -> float:
    """The absolute tolerance of the range ``[lo, hi]`` (:data:`RANGE_REL_TOL` of its larger bound, at least 1e-9)."""
    return RANGE_REL_TOL * max(1.0, abs(float(lo)), abs(float(hi)))
