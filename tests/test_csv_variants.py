"""Logs as they come (issue 24): columns appended mid-file, a header that reappears with another width,
header-less files of 155-165 fields -- each read within 0.5 % of the original's distance and energy
(they are read exactly: the same rows, the same values)."""

from __future__ import annotations

import numpy as np
import pytest
from csv_fixtures import I3_SUMMER, I3_WINTER, drive, i3_bytes, leaf_header, leaf_row, write

from gbe_filters.drivers.csv_log import read_csv_log


def distance_energy(tel) -> tuple[float, float]:
    dt = np.diff(tel.t)
    return float(np.sum(0.5 * (tel.speed_ms[1:] + tel.speed_ms[:-1]) * dt)), float(
        np.sum(0.5 * (tel.power_w[1:] + tel.power_w[:-1]) * dt)
    )


def rows(d, version, extra=0, ks=None):
    return [
        ",".join(leaf_row(d, k, version) + ["0"] * extra) for k in (ks if ks is not None else range(len(d)))
    ]


@pytest.fixture(scope="module")
def leaf():
    return drive(600, seed=21)


@pytest.fixture(scope="module")
def original(leaf, tmp_path_factory):
    p = write(
        tmp_path_factory.mktemp("o") / "o.csv", "\r\n".join([",".join(leaf_header(155)), *rows(leaf, 155)])
    )
    tel, r = read_csv_log(p, "leafspy")
    assert r.stats.total == 0 and len(tel) == len(leaf)
    return distance_energy(tel)


half = range(300)
rest = range(300, 600)


@pytest.mark.parametrize(
    "name, lines",
    [
        ("3 fields appended halfway, no new header", lambda d: [",".join(leaf_header(155)), *rows(d, 155, 0, half), *rows(d, 155, 3, rest)]),
        ("a 158-field header halfway", lambda d: [",".join(leaf_header(155)), *rows(d, 155, 0, half), ",".join(leaf_header(158)), *rows(d, 158, 0, rest)]),
        ("a 159-field header halfway, rows of 160", lambda d: [",".join(leaf_header(155)), *rows(d, 155, 0, half), ",".join(leaf_header(159)), *rows(d, 159, 1, rest)]),
        ("a 155-field header after 159-field rows", lambda d: [",".join(leaf_header(159)), *rows(d, 159, 1, half), ",".join(leaf_header(155)), *rows(d, 155, 0, rest)]),
        ("header-less, 155 fields", lambda d: rows(d, 155)),
        ("header-less, 160 fields", lambda d: rows(d, 159, 1)),
        ("header-less, 165 fields", lambda d: rows(d, 155, 10)),
        ("header-less, 155 then 165 fields", lambda d: [*rows(d, 155, 0, half), *rows(d, 155, 10, rest)]),
        ("header-less, then a header", lambda d: [*rows(d, 155, 0, half), ",".join(leaf_header(158)), *rows(d, 158, 0, rest)]),
    ],
)  # fmt: skip
def test_leafspy_variants_read_as_the_original(name, lines, leaf, original, tmp_path):
    tel, r = read_csv_log(write(tmp_path / "v.csv.gz", "\r\n".join(lines(leaf)) + "\r\n", gz=True), "leafspy")
    assert r.stats.total == 0, (name, r.stats.to_dict())
    dist, energy = distance_energy(tel)
    assert dist == pytest.approx(original[0], rel=5e-3) and energy == pytest.approx(original[1], rel=5e-3), (
        name
    )
    assert len(tel) == len(leaf)


def test_a_header_with_other_columns_is_read_by_its_names(tmp_path):
    """TUM i3: a header reappears with more columns in another order; the rows after it are read by it."""
    d = drive(800, dt=0.1, seed=22)
    whole = i3_bytes(d, I3_SUMMER).decode("latin-1").splitlines()
    cols = list(reversed(I3_WINTER))
    other = i3_bytes(d, cols).decode("latin-1").splitlines()
    mixed = whole[:401] + other[:1] + other[401:]
    a, ra = read_csv_log(write(tmp_path / "a.csv", "\n".join(whole) + "\n"), "tum-i3")
    b, rb = read_csv_log(write(tmp_path / "b.csv", "\n".join(mixed) + "\n"), "tum-i3")
    assert rb.stats.total == 0 and len(b) == len(a)
    np.testing.assert_allclose(b.speed_ms, a.speed_ms, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.power_w, a.power_w, rtol=1e-12)
    # the new header brings the heater's columns: read from there on, by name (the summer header has none)
    np.testing.assert_allclose(b.hvac_w[:400], a.hvac_w[:400], rtol=1e-12)
    assert np.all(b.hvac_w[400:] >= a.hvac_w[400:] - 1e-9) and np.any(b.hvac_w[400:] > a.hvac_w[400:] + 1.0)
    assert rb.layout is not None and rb.layout.header and rb.layout.n_fields == (len(I3_WINTER),)


def test_chunk_size_does_not_change_a_file_with_a_second_header(leaf, tmp_path):
    lines = [
        ",".join(leaf_header(155)),
        *rows(leaf, 155, 0, half),
        ",".join(leaf_header(158)),
        *rows(leaf, 158, 0, rest),
    ]
    p = write(tmp_path / "c.csv", "\r\n".join(lines) + "\r\n")
    a, _ = read_csv_log(p, "leafspy")
    for chunk in (1024, 4096, 77_777):
        b, _ = read_csv_log(p, "leafspy", chunk_bytes=chunk)
        np.testing.assert_array_equal(a.t, b.t)
        np.testing.assert_array_equal(a.power_w, b.power_w)
