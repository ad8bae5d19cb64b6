"""The Telemetry type: the optional aux_w field next to the eight positional ones."""

from __future__ import annotations

import numpy as np
import pytest

from gbe_filters.drivers.telemetry import Telemetry
from gbe_filters.errors import InputError


def _eight(n: int, start: float = 0.0) -> list[np.ndarray]:
    t = start + np.arange(n, dtype=float)
    return [t, t + 1, t + 2, t + 3, t + 4, t + 5, t + 6, t + 7]


def test_eight_positional_fields_still_work_and_aux_is_nan():
    tel = Telemetry(*_eight(4))
    assert len(tel) == 4
    assert tel.hvac_w.tolist() == [7.0, 8.0, 9.0, 10.0]
    assert tel.aux_w.shape == (4,) and np.isnan(tel.aux_w).all()


def test_aux_given_by_keyword_or_ninth_position():
    a = Telemetry(*_eight(3), aux_w=[100.0, 200.0, 300.0])
    b = Telemetry(*_eight(3), np.array([100.0, 200.0, 300.0]))
    assert a.aux_w.tolist() == b.aux_w.tolist() == [100.0, 200.0, 300.0]


def test_aux_length_is_checked():
    with pytest.raises(InputError, match="aux_w"):
        Telemetry(*_eight(3), aux_w=[1.0, 2.0])


def test_concat_slice_empty_carry_aux():
    with_aux = Telemetry(*_eight(3), aux_w=[1.0, 2.0, 3.0])
    without = Telemetry(*_eight(2, start=10.0))
    both = Telemetry.concat([with_aux, without])
    assert both.t.tolist() == [0.0, 1.0, 2.0, 10.0, 11.0]
    assert both.aux_w[:3].tolist() == [1.0, 2.0, 3.0] and np.isnan(both.aux_w[3:]).all()
    part = both.slice(1, 3)
    assert part.aux_w.tolist() == [2.0, 3.0] and part.t.tolist() == [1.0, 2.0]
    empty = Telemetry.empty()
    assert len(empty) == 0 and empty.aux_w.shape == (0,)
    assert len(Telemetry.concat([])) == 0
