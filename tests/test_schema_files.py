"""Vehicle and model files checked as a schema (issue 26): nesting depth, integer size, finite and physical
bounds, degenerate ranges, covariances that are not positive definite, number pairs, non-finite fits.

Each case is a one-line error and exit 2 at the command line; before, most were internal errors
(RecursionError, OverflowError, ZeroDivisionError, LinAlgError: exit 1) or silently accepted.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gbe_filters.errors import ModelFileError, VehicleError
from gbe_filters.model.greybox import GreyBoxModel
from gbe_filters.model.modelfile import model_to_dict, parse_model_file
from gbe_filters.model.vehicle_file import load_vehicle_file
from gbe_filters.replay.cli import main

LEAF = Path(__file__).resolve().parents[1] / "gbe_filters" / "data" / "vehicles" / "leaf-2013-24.toml"
ROAD_LOAD = 'model = "road-load"\na_n = 150.0\nb_n_per_ms = 1.0\nc_n_per_ms2 = 0.5\nc3 = 0.05\ntest_temperature_c = 20.0'

VEHICLE_CASES = {
    "deep_array": (None, "\n[x]\ny = " + "[" * 50_000 + "]" * 50_000 + "\n", "nested too deeply"),
    "deep_table": (None, "a = " + "{b = " * 50_000 + "1" + "}" * 50_000 + "\n", "nested too deeply"),
    "int_400_digits": ("kerb_kg = 1520.0", "kerb_kg = " + "9" * 400, "kerb_kg must be a finite number"),
    "kerb_2_63": ("kerb_kg = 1520.0", "kerb_kg = 9223372036854775807", "kerb_kg must be a finite number"),
    "payload_2_63": ("payload_kg = [0.0, 450.0]", "payload_kg = [0, 9223372036854775807]", "payload_kg"),
    "speed_1e300": ("speed_ms = [5.0, 40.0]", "speed_ms = [5, 1e300]", "speed range must lie below"),
    "speed_1e-9_wide": ("speed_ms = [5.0, 40.0]", "speed_ms = [5.0, 5.000000001]", "at least 1 wide"),
    "speed_string": ("speed_ms = [5.0, 40.0]", 'speed_ms = "56"', "must be a pair"),
    "cd_1e300": ("cd = 0.28", "cd = 1e300", "aero.cd must be a finite number"),
    "heating_1e300": ("heating_w_per_k = 100.0", "heating_w_per_k = 1e300", "heating_w_per_k must be within"),
    "aux_1e300": ("base_w = 250.0", "base_w = 1e300", "aux_w must be <="),
    "road_load_1_minus_c3_t_zero": (
        'model = "paper"\nc1 = 0.00961                 # 0.008 at 25 C / 0.8325\nc2 = 0.0\nc3 = 0.0067',
        ROAD_LOAD,
        "1 - c3 T > 0",
    ),
}


def _vehicle_file(tmp_path: Path, case: str) -> Path:
    old, new, _ = VEHICLE_CASES[case]
    text = LEAF.read_text()
    if old is None:
        text += new
    else:
        assert old in text
        text = text.replace(old, new, 1)
    path = tmp_path / f"{case}.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("case", sorted(VEHICLE_CASES))
def test_hostile_vehicle_file_is_one_vehicle_error(case, tmp_path):
    with pytest.raises(VehicleError, match=VEHICLE_CASES[case][2]) as info:
        load_vehicle_file(_vehicle_file(tmp_path, case))
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "case", ["deep_array", "int_400_digits", "kerb_2_63", "speed_1e300", "speed_1e-9_wide"]
)
def test_hostile_vehicle_file_at_the_command_line(case, tmp_path, capsys):
    path = _vehicle_file(tmp_path, case)
    code = main(
        ["fit", "--vehicle", str(path), "--sets", "32", "--points", "6", "--out", str(tmp_path / "m.json")]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err and "internal error" not in err
    assert VEHICLE_CASES[case][2] in err
    assert not (tmp_path / "m.json").exists()


def _model(edit) -> bytes:
    d = model_to_dict(GreyBoxModel.default())
    edit(d)
    return json.dumps(d).encode()


def _set_cov(kind: str):
    def edit(d):
        c = np.array(d["regimes"]["main"]["cov"])
        if kind == "negative":
            c[3, 3] = -c[3, 3]
        elif kind == "zero":
            c[:] = 0.0
        elif kind == "rank1":
            s = np.sqrt(np.diag(c))
            c = np.outer(s, s)
        d["regimes"]["main"]["cov"] = c.tolist()

    return edit


MODEL_CASES = {
    "deep_json": (None, "nested too deeply"),
    "cov_negative": (_set_cov("negative"), "negative variance"),
    "cov_zero": (_set_cov("zero"), "cov is zero"),
    "cov_rank1": (_set_cov("rank1"), "not positive definite"),
    "config_string": (lambda d: d["metadata"].__setitem__("config", "x"), "metadata.config is not an object"),
    "speed_string_56": (lambda d: d["ranges"].__setitem__("speed_ms", "56"), "ranges.speed_ms is not a pair"),
    "range_3_numbers": (
        lambda d: d["ranges"].__setitem__("speed_ms", [5, 6, 7]),
        "ranges.speed_ms is not a pair",
    ),
    "range_huge_int": (
        lambda d: d["ranges"].__setitem__("speed_ms", [5, 10**400]),
        "ranges.speed_ms is not a pair",
    ),
}


@pytest.mark.parametrize("case", sorted(MODEL_CASES))
def test_hostile_model_file_is_one_model_file_error(case, tmp_path, capsys):
    edit, words = MODEL_CASES[case]
    raw = ("[" * 50_000 + "]" * 50_000).encode() if edit is None else _model(edit)
    with pytest.raises(ModelFileError, match=words) as info:
        parse_model_file(raw, "m.json")
    assert "\n" not in str(info.value)
    path = tmp_path / "m.json"
    path.write_bytes(raw)
    assert main(["validate", "--model", str(path), "--n-test", "10"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err


def test_a_fixed_sub_parameter_is_still_a_valid_covariance():
    def fix(d):  # b3_1's row and column zero: fixed, as the fleet's posteriors have it
        c = np.array(d["regimes"]["main"]["cov"])
        c[5, :] = c[:, 5] = 0.0
        d["regimes"]["main"]["cov"] = c.tolist()

    fields = parse_model_file(_model(fix), "m.json")
    assert fields["cov"]["main"][5, 5] == 0.0


def test_a_model_with_non_finite_numbers_is_never_written(tmp_path, monkeypatch, capsys):
    """``gbe fit`` refuses (exit 2) to write a model with NaNs, e.g. from a fit that diverged."""
    import gbe_filters.fit.training as training

    def nan_fit(cfg, progress=None):  # the constructor refuses NaN: a fit that diverges in place after it
        model = GreyBoxModel.default()
        model.theta["main"][2] = np.nan
        return model

    monkeypatch.setattr(training, "fit_model", nan_fit)
    out = tmp_path / "m.json"
    code = main(["fit", "--sets", "32", "--points", "6", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "non-finite" in err and len(err.strip().splitlines()) == 1
    assert not out.exists() and list(tmp_path.iterdir()) == []
