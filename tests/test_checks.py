"""The one number validator: what it accepts, and the one-line error it gives."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gbe_filters.checks import describe, number, optional_number
from gbe_filters.errors import InputError


@pytest.mark.parametrize(
    "x, kw, want",
    [
        (0.5, {"lo": 0.0, "hi": 1.0, "lo_open": True}, 0.5),
        (1, {"lo": 0.0, "hi": 1.0, "lo_open": True}, 1.0),
        (np.float32(2.5), {"lo": 0.0}, 2.5),
        (-3, {}, -3.0),
    ],
)
def test_accepted_numbers_come_back_as_floats(x, kw, want):
    got = number(x, "x", **kw)
    assert type(got) is float and got == want


@pytest.mark.parametrize(
    "x, kw, message",
    [
        (0.0, {"lo": 0.0, "hi": 1.0, "lo_open": True}, "forgetting must be in (0, 1], got 0.0"),
        (1.5, {"lo": 0.0, "hi": 1.0, "lo_open": True}, "forgetting must be in (0, 1], got 1.5"),
        (math.nan, {}, "forgetting must be a finite number, got nan"),
        (math.inf, {"lo": 0.0}, "forgetting must be a finite number >= 0, got inf"),
        ("0.5", {}, "forgetting must be a finite number, got '0.5'"),
        (True, {}, "forgetting must be a finite number, got True"),
        (None, {}, "forgetting must be a finite number, got None"),
        ([1.0], {}, "forgetting must be a finite number, got [1.0]"),
        (10**400, {}, "forgetting must be a finite number, got 1000"),
        (0.0, {"lo": 0.0, "lo_open": True}, "forgetting must be a finite number > 0, got 0.0"),
        (2.0, {"hi": 1.0, "hi_open": True}, "forgetting must be a finite number < 1, got 2.0"),
    ],
)
def test_refused_values_get_one_line_naming_the_value(x, kw, message):
    with pytest.raises(InputError) as exc:
        number(x, "forgetting", **kw)
    assert str(exc.value).startswith(message) and "\n" not in str(exc.value)


def test_optional_numbers_allow_none_and_say_so():
    assert optional_number(None, "saturation", lo=0.0) is None
    assert optional_number(0.1, "saturation", lo=0.0) == 0.1
    with pytest.raises(InputError, match=r"saturation must be a fraction >= 0 or None, got -1"):
        optional_number(-1, "saturation", lo=0.0, must="a fraction >= 0")


def test_describe():
    assert describe() == "a finite number"
    assert describe(1.0, 1e5) == "in [1, 100000]"
    assert describe(0.0, 1.0, hi_open=True) == "in [0, 1)"


def test_settings_use_it():
    """The estimators' and the online model's settings refuse through the one validator."""
    from gbe_filters.filters import RLS
    from gbe_filters.filters.online import OnlineModel
    from gbe_filters.model.greybox import GreyBoxModel

    m = GreyBoxModel.default()
    with pytest.raises(InputError, match=r"forgetting must be in \(0, 1\], got '0.99'"):
        RLS.from_model(m, forgetting="0.99")
    with pytest.raises(
        InputError, match=r"var_bound must be >= 1 \(a multiple of the prior variance\) or None"
    ):
        RLS.from_model(m, var_bound=0.5)
    with pytest.raises(InputError, match=r"saturation must be a fraction >= 0 or None, got nan"):
        OnlineModel(m, estimator="rls", saturation=math.nan)
