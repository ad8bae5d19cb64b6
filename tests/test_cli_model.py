"""CLI smoke for gbe fit / gbe validate: outputs, --json schema, one-line errors with exit 2."""

import json
import subprocess
import sys

import pytest

from gbe_filters.replay.cli import main


def run_cli(*args):
    p = subprocess.run(
        [sys.executable, "-m", "gbe_filters.replay", *args], capture_output=True, text=True, timeout=300
    )
    return p.returncode, p.stdout, p.stderr


def test_fit_then_validate_json(tmp_path):
    out = tmp_path / "m.json"
    rc, _, err = run_cli("fit", "--sets", "60", "--points", "25", "--seed", "2", "--out", str(out), "--quiet")
    assert rc == 0, err
    assert err == ""
    rc, so, err = run_cli(
        "validate", "--model", str(out), "--n-test", "500", "--json", "--plots", str(tmp_path / "p")
    )
    assert rc == 0, err
    d = json.loads(so)
    for key in (
        "max_rel_error",
        "p99_rel_error",
        "mean_rel_error",
        "max_rel_error_exact_region",
        "n_test",
        "n_excluded",
    ):
        assert isinstance(d[key], (int, float))
    assert d["n_test"] == 500
    assert 0 < d["mean_rel_error"] < d["max_rel_error"] < 1
    for row in d["table_vi"]:
        assert {"temperature_c", "greybox_kj", "baseline_kj", "simple_kj"} <= set(row)
    for row in d["table_vii"]:
        assert {"wind_ms", "greybox_kj", "baseline_kj", "simple_kj"} <= set(row)
    for name in ("fig4_scenarios.png", "fig5_accuracy.png", "fig8_surface.png"):
        assert (tmp_path / "p" / name).stat().st_size > 1000


def test_validate_default_model_text(capsys):
    assert main(["validate", "--n-test", "300"]) == 0
    out = capsys.readouterr().out
    assert "Table VI" in out and "Table VII" in out and "exact region" in out


@pytest.mark.parametrize(
    "args",
    [
        ["validate", "--model", "/nonexistent/model.json"],
        ["fit", "--sets", "3", "--quiet"],
        ["fit", "--sets", "many"],
        ["validate", "--n-test", "2"],
        ["nosuchcommand"],
    ],
)
def test_bad_input_one_line_exit_2(args, tmp_path):
    rc, so, err = run_cli(*args)
    assert rc == 2
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_malformed_model_file_one_line(tmp_path):
    p = tmp_path / "m.json"
    p.write_text('{"format": "gbe-filters/greybox-model", "schema_version": 7}')
    rc, _, err = run_cli("validate", "--model", str(p))
    assert rc == 2 and "schema version" in err and len(err.strip().splitlines()) == 1


def test_an_output_directory_that_cannot_be_one_is_a_one_line_error(capsys, tmp_path):
    from cli_run import gbe

    afile = tmp_path / "afile"
    afile.write_text("x")
    for argv, message in (
        (("validate", "--plots", afile), "is a file, not a directory"),
        (("validate", "--plots", tmp_path / "no" / "such" / "dir"), "does not exist"),
        (("demo", "--out-dir", afile), "is a file, not a directory"),
    ):
        code, out, err = gbe(capsys, *argv)
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "no").exists()  # nothing created on the way
