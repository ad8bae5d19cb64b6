"""``gbe route --vehicle``: the own car in one step (issue 25), its model fitted in the process."""

from __future__ import annotations

import json

from cli_run import gbe

from gbe_filters.replay.config import fitted_vehicle_model


def test_route_for_a_preset_vehicle_in_one_command(capsys):
    code, out, err = gbe(
        capsys, "route", "--from", "a0b0", "--to", "f5e5", "--vehicle", "leaf-ze1-62", "--json"
    )
    assert code == 0, err
    leaf = json.loads(out)
    assert leaf["vehicle"] == "leaf-ze1-62" and "fitted" in leaf["model"]
    code, out, _ = gbe(capsys, "route", "--from", "a0b0", "--to", "f5e5", "--json")
    paper = json.loads(out)
    assert paper["vehicle"] == "paper"
    e = lambda d: d["energy_j"]  # noqa: E731
    assert e(leaf) > 1.3 * e(paper)  # a 1.8 t car against the paper's 1.1 t one
    m = fitted_vehicle_model("leaf-ze1-62")
    lo, hi = m.ranges["mass_kg"]
    assert lo <= m.vehicle.driving_mass_kg <= hi


def test_a_model_of_another_vehicle_is_refused(capsys):
    code, _, err = gbe(capsys, "route", "--from", "a0b0", "--to", "f5e5", "--vehicle", "leaf-ze1-62",
                       "--model", "gbe_filters/data/default_model.json")  # fmt: skip
    assert code == 2 and "is of vehicle 'paper', not 'leaf-ze1-62'" in err
