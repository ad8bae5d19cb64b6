"""0.1's module paths still import -- the same module objects -- with a DeprecationWarning naming the new path."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from gbe_filters._moved import MOVED

ROOT = Path(__file__).resolve().parents[1]


def test_every_moved_module_is_at_its_new_path_and_not_at_the_old():
    for old, new in MOVED.items():
        assert (ROOT / (new.replace(".", "/") + ".py")).is_file(), new
        assert not (ROOT / (old.replace(".", "/") + ".py")).exists(), old


def run(code: str, *flags: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *flags, "-c", code], capture_output=True, text=True, timeout=120)


def test_old_paths_give_the_new_modules_with_a_warning():
    code = """
import warnings
warnings.simplefilter("always")
with warnings.catch_warnings(record=True) as caught:
    import gbe_filters.greybox as old
    from gbe_filters.online import OnlineModel
import gbe_filters.model.greybox as new
import gbe_filters.filters.online as online
assert old is new and OnlineModel is online.OnlineModel
assert old.GreyBoxModel.default().vehicle.name == "paper"
msgs = [str(w.message) for w in caught if issubclass(w.category, DeprecationWarning)]
assert any("gbe_filters.greybox moved to gbe_filters.model.greybox" in m for m in msgs), msgs
assert any("gbe_filters.online moved to gbe_filters.filters.online" in m for m in msgs), msgs
print("ok")
"""
    p = run(code)
    assert p.returncode == 0 and p.stdout.strip() == "ok", p.stderr


def test_the_warning_can_be_made_an_error_and_unknown_names_stay_unknown():
    p = run("import gbe_filters.training", "-W", "error::DeprecationWarning")
    assert p.returncode != 0 and "gbe_filters.training moved to gbe_filters.fit.training" in p.stderr
    p = run("import gbe_filters.no_such_module")
    assert p.returncode != 0 and "ModuleNotFoundError" in p.stderr
