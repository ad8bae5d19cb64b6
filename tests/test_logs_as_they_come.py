"""Real logs as they come (issue 24): the profile chosen from the header, loss said out loud, a file with
nothing usable an error, most segments out of range a hint, the per-trip table in the text output."""

from __future__ import annotations

import json

import pytest
from cli_run import gbe
from csv_fixtures import I3_SUMMER, drive, i3_bytes, leaf_header, leaf_row, leaf_text, write

from gbe_filters.drivers.csv_detect import detect_csv_profile, looks_like_can_log, score_csv_profiles
from gbe_filters.errors import ProfileError

run = gbe


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("logs")
    i3 = [
        write(d / f"TripC0{k}.csv.gz", i3_bytes(drive(3000, dt=0.1, seed=70 + k), I3_SUMMER), gz=True)
        for k in (1, 2)
    ]
    leaf = write(d / "Log_1.csv", leaf_text(drive(300, seed=71), 158))
    bare = write(d / "Log_2.csv", leaf_text(drive(300, seed=72), 155, header=False))
    return {"i3": i3, "leaf": leaf, "bare": bare, "dir": d}


def test_the_profile_is_chosen_from_the_header(files):
    assert detect_csv_profile(files["i3"][0]) == "tum-i3"
    assert detect_csv_profile(files["leaf"]) == "leafspy"
    assert detect_csv_profile(files["bare"]) == "leafspy"  # header-less LeafSpy rows, by position
    odd = write(files["dir"] / "odd.csv", "time;speed;power\n1;2;3\n")
    with pytest.raises(ProfileError, match="matches no bundled CSV profile.*closest"):
        detect_csv_profile(odd)
    ranked = score_csv_profiles(files["i3"][0])
    assert ranked[0].matched and not ranked[1].matched
    can = write(files["dir"] / "x.log", "(1600000000.000000) can0 123#DEADBEEF\n")
    assert looks_like_can_log(can) and not looks_like_can_log(files["leaf"])


def test_replay_without_profile_reads_the_logs_by_their_header(capsys, files):
    code, out, err = run(capsys, "replay", *files["i3"], "--vehicle", "bmw-i3-60ah", "--json", "--quiet")
    assert code == 0, err
    s = json.loads(out)
    assert s["profile"] == "tum-i3" and s["distance_m"] > 1000
    code, _, err = run(capsys, "replay", files["i3"][0], files["leaf"], "--json")
    assert code == 2 and "different profiles" in err and len(err.strip().splitlines()) == 1
    code, _, err = run(capsys, "replay", files["dir"] / "x.log")
    assert code == 2 and "CAN log" in err


def test_a_wrong_profile_is_an_error_naming_the_file_and_the_closest_profile(capsys, files):
    code, out, err = run(capsys, "replay", files["i3"][0], "--profile", "leafspy")
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert str(files["i3"][0]) in err and "nothing usable" in err and "looks like profile tum-i3" in err
    assert "distance 0.000 km" in out  # the summary is still reported
    # among other files: they are replayed and reported, the run is an error unless told to skip such files
    argv = ("replay", files["leaf"], files["bare"], files["i3"][0], "--profile", "leafspy", "--json")
    code, out, err = run(capsys, *argv)
    assert code == 2 and json.loads(out)["distance_m"] > 1000 and err.count("nothing usable") == 1
    code, out, err = run(capsys, *argv, "--skip-unusable")
    assert code == 0 and "warning" in err and json.loads(out)["unusable_logs"]
    empty = write(files["dir"] / "empty.csv", "")
    code, _, err = run(capsys, "replay", empty, "--profile", "leafspy")
    assert code == 2 and "empty.csv" in err
    code, _, err = run(capsys, "replay", empty)  # auto: nothing to choose from
    assert code == 2 and "empty file" in err


def test_a_run_that_ends_in_the_unusable_error_leaves_earlier_outputs_as_they_were(capsys, files, tmp_path):
    out, model, plot = tmp_path / "rows.csv", tmp_path / "model.json", tmp_path / "replay.png"
    outputs = ("--out", out, "--save-model", model, "--plot", plot, "--profile", "leafspy", "--quiet")
    code, _, err = run(capsys, "replay", files["leaf"], *outputs)
    assert code == 0, err
    before = [p.read_bytes() for p in (out, model, plot)]
    empty = write(files["dir"] / "nothing.csv", "")
    for logs in ((empty,), (files["bare"], empty)):  # alone, and after a good log
        code, _, err = run(capsys, "replay", *logs, *outputs)
        assert code == 2 and "nothing.csv" in err and "--out, --save-model, --plot not written" in err
        assert [p.read_bytes() for p in (out, model, plot)] == before
        assert not (tmp_path / "rows.csv.partial").exists()
    code, _, err = run(capsys, "replay", files["bare"], empty, *outputs, "--skip-unusable")
    assert code == 0 and "warning" in err and [p.read_bytes() for p in (out, model, plot)] != before


def test_a_file_that_loses_rows_says_so(capsys, files):
    d = drive(300, seed=73)
    lines = leaf_text(d, 155).split("\r\n")
    for k in range(40, 60):
        lines[k] = lines[k].replace(",", ";", 5)  # twenty broken rows
    p = write(files["dir"] / "lossy.csv", "\r\n".join(lines))
    code, _, err = run(capsys, "replay", p, "--vehicle", "leaf-2013-24", "--quiet")
    assert code == 0
    warn = [ln for ln in err.splitlines() if "lossy.csv" in ln]
    assert len(warn) == 1 and "20 of 300 rows skipped (6.7%)" in warn[0] and "line 41" in warn[0]


def test_most_segments_out_of_range_suggest_the_vehicle(capsys, files):
    heavy = write(files["dir"] / "heavy.csv", leaf_text(drive(400, seed=74), 155))
    code, out, err = run(capsys, "replay", heavy, "--mass", "2500")  # the paper's car: 1000..1200 kg
    assert code == 0
    assert "outside the model's ranges" in err and "--vehicle" in err and "mass_kg 1000..1200" in err
    assert "outside the model's ranges" in out


def test_quiet_hides_the_progress_not_the_result(capsys, files):
    code, out, err = run(capsys, "replay", *files["i3"], "--vehicle", "bmw-i3-60ah", "--quiet")
    assert code == 0 and "distance" in out and err == ""
    lines = out.splitlines()
    table = lines[next(i for i, ln in enumerate(lines) if ln.startswith("trip ") and "Wh/km" in ln) :]
    assert table[0].split()[:4] == ["trip", "km", "kWh", "Wh/km"]
    assert [ln.split()[0] for ln in table[1:]] == [p.name for p in files["i3"]]
    first, second = table[1].split(), table[2].split()
    assert first[-1].endswith("%") and second[-1].endswith("%")
    assert 50 < float(first[3]) < 400  # Wh/km of an i3


def test_leaf_rows_of_many_widths_in_one_file(capsys, files):
    d = drive(300, seed=75)
    lines = [",".join(leaf_header(155))]
    lines += [",".join(leaf_row(d, k, 155)) for k in range(150)]
    lines += [",".join(leaf_row(d, k, 155) + ["0"] * 3) for k in range(150, 300)]
    p = write(files["dir"] / "grow.csv", "\r\n".join(lines))
    code, out, err = run(capsys, "replay", p, "--vehicle", "leaf-2013-24", "--json", "--quiet")
    assert code == 0 and err == ""
    s = json.loads(out)
    assert s["logs"][0]["bad_lines"]["total"] == 0 and s["distance_m"] > 1000


def test_an_undecodable_file_name_is_one_printable_error_line(capsys):
    """Found by test_fuzz_can's random arguments once --profile became optional: the name reached stderr."""
    code, _, err = run(capsys, "replay", "\udcff\udcfe")
    assert code == 2 and err == "gbe replay: error: \\udcff\\udcfe: cannot read log (no such file)\n"


def test_a_can_log_that_loses_lines_says_how_many_of_its_lines(capsys, tmp_path):
    import gzip
    from pathlib import Path

    import gbe_filters.data

    lines = (
        gzip.open(Path(gbe_filters.data.__file__).with_name("sample_drive.log.gz"), "rt").read().splitlines()
    )
    out = []
    for k, x in enumerate(lines):  # 300 garbage lines, and 1,320 frames of an id the profile does not use
        out.append(x if k % 44 else "(garbage) not a frame")
        if k % 10 == 0:
            out.append(x.split(" ")[0] + " vcan0 7DF#0201050000000000")
    log = write(tmp_path / "lossy.log", "\n".join(out) + "\n")
    code, _, err = run(capsys, "replay", log, "--profile", "gbe-sim", "--quiet")
    assert code == 0 and f"300 of {len(out)} lines skipped (2.1%)" in err, err


def test_a_damaged_gzip_log_is_said_to_be_damaged(capsys, tmp_path):
    from pathlib import Path

    import gbe_filters.data

    raw = Path(gbe_filters.data.__file__).with_name("sample_drive.log.gz").read_bytes()
    cut = tmp_path / "cut.log.gz"
    cut.write_bytes(raw[: len(raw) // 2])  # a download that stopped half way
    code, out, err = run(capsys, "replay", cut, "--profile", "gbe-sim")
    assert code == 0 and "the file is damaged" in err and "the rest is lost" in err
    assert (
        "bad lines" in out
        and "corrupt_file 1" in out
        and "{" not in out.split("bad lines")[1].splitlines()[0]
    )


def test_a_resume_from_a_checkpoint_without_the_line_count_does_not_guess_a_share(capsys, tmp_path):
    """A checkpoint written before the count of lines read was kept: the log in progress's skipped lines are
    said without a share of its lines (its lines before the resume are not known)."""
    import gzip
    from pathlib import Path

    import gbe_filters.data
    from gbe_filters.replay.checkpoint import load_checkpoint, save_checkpoint

    lines = (
        gzip.open(Path(gbe_filters.data.__file__).with_name("sample_drive.log.gz"), "rt").read().splitlines()
    )
    a = write(tmp_path / "a.log", "\n".join(lines[: len(lines) // 2]) + "\n")
    b = write(tmp_path / "b.log", "\n".join(x if k % 44 else "garbage" for k, x in enumerate(lines)) + "\n")
    ck = tmp_path / "ck.json"
    argv = ("replay", a, b, "--profile", "gbe-sim", "--checkpoint", ck, "--checkpoint-every", "1", "--json")
    code, whole, err = run(capsys, *argv)
    assert code == 0 and "300 of 13200 lines skipped (2.3%)" in err
    state = load_checkpoint(str(ck) + ".prev")  # the one before the last: inside b.log
    assert state["position"]["file"] == 1 and state["position"]["reader"] is not None
    state["files"].pop("read")
    save_checkpoint(ck, state)
    code, again, err = run(capsys, *argv, "--resume")
    assert code == 0 and "300 lines skipped" in err and "%" not in err
    assert json.loads(again)["theta"] == json.loads(whole)["theta"]
