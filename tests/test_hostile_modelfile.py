"""Hostile input for the model-file loader and the fit/validate CLI arguments (issue 7).

Outcome is always: parsed, or ModelFileError / one-line error with exit 2 -- never another exception.
"""

import json

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gbe_filters.errors import ModelFileError
from gbe_filters.model.greybox import GreyBoxModel
from gbe_filters.model.modelfile import model_to_dict, parse_model_file
from gbe_filters.replay.cli import main

VALID = json.dumps(model_to_dict(GreyBoxModel.default())).encode()

json_values = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=10), inner, max_size=5),
    max_leaves=30,
)


def _outcome(raw: bytes) -> str:
    try:
        parse_model_file(raw, "fuzz")
    except ModelFileError as exc:
        assert "\n" not in str(exc)
        return "error"
    return "parsed"


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=2000))
def test_random_bytes(raw):
    assert _outcome(raw) in ("parsed", "error")


@settings(max_examples=300, deadline=None)
@given(json_values)
def test_random_json(value):
    assert _outcome(json.dumps(value).encode()) == "error"


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, len(VALID) - 1), st.integers(1, 50), st.binary(min_size=0, max_size=8))
def test_mutated_valid_file(pos, cut, junk):
    raw = VALID[:pos] + junk + VALID[pos + cut :]
    assert _outcome(raw) in ("parsed", "error")


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(list(model_to_dict(GreyBoxModel.default()))), json_values)
def test_replaced_field(key, value):
    d = json.loads(VALID)
    d[key] = value
    assert _outcome(json.dumps(d).encode()) in ("parsed", "error")


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    args=st.lists(
        st.sampled_from(
            [
                "--sets",
                "--points",
                "--noise",
                "--seed",
                "--s5",
                "--n-test",
                "-1",
                "0",
                "nan",
                "x",
                "1e9",
                "--json",
                "weighted",
            ]
        ),
        max_size=4,
    ),
    cmd=st.sampled_from(["fit", "validate"]),
)
def test_cli_arguments(args, cmd, capsys, tmp_path):
    # cap the work hypothesis can ask for: huge sizes are a valid request, not a crash
    if any(a in ("1e9",) for a in args):
        return
    try:
        argv = [cmd, "--quiet", "--sets", "20", "--points", "10", "--out", str(tmp_path / "m.json"), *args]
        rc = main(argv if cmd == "fit" else [cmd, "--n-test", "50", *args])
    except SystemExit as exc:  # argparse: one line, exit 2
        rc = exc.code
    err = capsys.readouterr().err
    assert rc in (0, 2)
    if rc == 2:
        assert "Traceback" not in err and len(err.strip().splitlines()) == 1
