"""The three folders install as one import package, ``gbe_filters`` (regular and editable installs).

``drivers/`` and ``replay/`` become ``gbe_filters.drivers`` and
``gbe_filters.replay``; nothing called ``drivers`` or ``replay`` lands in
site-packages, so a user's own ``replay/`` or ``drivers/`` folder cannot
shadow ours (or ours theirs).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

PROBE = """
import json, sys
import drivers, replay                       # the user's own folders
import gbe_filters, gbe_filters.drivers.can_decode, gbe_filters.replay.cli
print(json.dumps({"gbe_filters": gbe_filters.__file__, "drivers": gbe_filters.drivers.__file__,
                  "replay": gbe_filters.replay.__file__, "user_drivers": drivers.MINE, "user_replay": replay.MINE}))
"""


def user_folder(tmp_path: Path) -> Path:
    """A user's project with its own ``drivers/`` and ``replay/`` packages (which lack our modules)."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    for name in ("drivers", "replay"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text(f"MINE = {name!r}\n")
    (tmp_path / "probe.py").write_text(PROBE)
    return tmp_path


def run_probe(folder: Path, env: dict | None = None) -> dict:
    p = subprocess.run(
        [sys.executable, "probe.py"], cwd=folder, capture_output=True, text=True, timeout=120, env=env
    )
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


def test_editable_install_is_not_shadowed_by_a_users_folders_and_runs_the_demo(tmp_path):
    folder = user_folder(tmp_path)
    got = run_probe(folder)
    assert got["user_drivers"] == "drivers" and got["user_replay"] == "replay"
    assert Path(got["drivers"]).parent == ROOT / "drivers" and Path(got["replay"]).parent == ROOT / "replay"
    gbe = Path(sys.executable).with_name("gbe")
    cmd = [str(gbe)] if gbe.exists() else [sys.executable, "-m", "gbe_filters.replay"]
    p = subprocess.run(
        [*cmd, "demo", "--duration", "120", "--out-dir", "out", "--json", "--quiet"],
        cwd=folder,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert s["segments"] > 0 and s["frames_lost"] == 0 and (folder / "out" / "summary.json").is_file()


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    src = (
        tmp_path_factory.mktemp("src") / "gbe-filters"
    )  # build from a copy: setuptools writes build/ beside the sources
    shutil.copytree(
        ROOT,
        src,
        ignore=shutil.ignore_patterns(
            ".git",
            ".venv",
            "venv",
            "build",
            "*.egg-info",
            "__pycache__",
            ".pytest_cache",
            ".hypothesis",
            "gbe-demo-out",
        ),
    )
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(out),
            str(src),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    if p.returncode != 0 and "setuptools" in (p.stderr + p.stdout):
        pytest.skip(f"cannot build a wheel offline here: {p.stderr.strip().splitlines()[-1:]}")
    assert p.returncode == 0, p.stderr
    (whl,) = out.glob("gbe_filters-*.whl")
    return whl


def test_wheel_holds_one_top_level_package(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"gbe_filters"}
    for must in (
        "gbe_filters/drivers/can_decode.py",
        "gbe_filters/replay/cli.py",
        "gbe_filters/data/default_model.json",
        "gbe_filters/data/gbe_sim.dbc",
        "gbe_filters/py.typed",  # PEP 561: type checkers use the package's own hints
    ):
        assert must in names
    entry = next(n for n in names if n.endswith("entry_points.txt"))
    assert "gbe = gbe_filters.replay.entry:main" in zipfile.ZipFile(wheel).read(entry).decode()


def test_regular_install_is_not_shadowed_by_a_users_folders(tmp_path, wheel):
    target = tmp_path / "site"
    p = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    installed = {x.name for x in target.iterdir() if not x.name.endswith(".dist-info")} - {
        "bin"
    }  # bin/: the gbe script
    assert installed == {"gbe_filters"}
    folder = user_folder(tmp_path / "user")
    got = run_probe(folder, env={**os.environ, "PYTHONPATH": str(target)})
    assert Path(got["gbe_filters"]).is_relative_to(target) and Path(got["drivers"]).is_relative_to(target)
    assert got["user_drivers"] == "drivers" and got["user_replay"] == "replay"


def source_modules() -> list[str]:
    """Every module of the source tree under its installed name (``drivers/x.py`` -> ``gbe_filters.drivers.x``)."""
    names = []
    for folder, prefix in (
        ("gbe_filters", "gbe_filters"),
        ("drivers", "gbe_filters.drivers"),
        ("replay", "gbe_filters.replay"),
    ):
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = list(path.relative_to(ROOT / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            if parts and parts[-1] == "__main__":
                continue  # importing it runs the command line; `python -m` is run below instead
            names.append(".".join([prefix, *parts]))
    return names


IMPORT_ALL = """
import importlib, json, sys
out = {}
for name in json.loads(sys.argv[1]):
    try:
        out[name] = importlib.import_module(name).__file__
    except Exception as exc:  # reported, with its module, by the assertion in the test
        out[name] = "FAILED: " + type(exc).__name__ + ": " + str(exc)
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def fresh_venv(tmp_path_factory, wheel) -> Path:
    """A new venv holding only the wheel; its dependencies are this test run's (no network needed).

    The running environment's site-packages is put on the venv's path by a ``.pth`` line, which adds
    the folder but runs none of its own ``.pth`` files: the editable install's finder stays off, so
    ``gbe_filters`` can only come from the wheel.
    """
    venv = tmp_path_factory.mktemp("venv") / "fresh"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    site = subprocess.run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    deps = subprocess.run(
        [sys.executable, "-c", "import numpy, os; print(os.path.dirname(os.path.dirname(numpy.__file__)))"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    Path(site, "zz_test_dependencies.pth").write_text(deps + "\n")
    p = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "-q", str(wheel)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    return venv


def test_wheel_in_a_fresh_venv_imports_every_module_and_runs_compare_and_demo(fresh_venv, tmp_path):
    py, gbe = fresh_venv / "bin" / "python", fresh_venv / "bin" / "gbe"
    names = source_modules()
    assert {"gbe_filters.compare", "gbe_filters.drivers.candump", "gbe_filters.replay.cli"} <= set(names)
    p = subprocess.run(
        [str(py), "-c", IMPORT_ALL, json.dumps(names)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    got = json.loads(p.stdout)
    failed = {k: v for k, v in got.items() if v.startswith("FAILED")}
    assert not failed, failed
    outside = {k: v for k, v in got.items() if not Path(v).is_relative_to(fresh_venv)}
    assert not outside, f"modules not imported from the wheel: {outside}"
    p = subprocess.run(
        [str(py), "-c", "from gbe_filters import compare_estimators, OnlineModel, GreyBoxModel"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    env = {**os.environ, "MPLBACKEND": "Agg"}

    def run_gbe(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [str(gbe), *args], cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env
        )

    p = run_gbe("compare", "--scenario", "fig6", "--segments", "10", "--json")
    assert p.returncode == 0, p.stderr
    assert set(json.loads(p.stdout)["estimators"]) >= {"imm", "rls", "kf"}
    p = run_gbe("demo", "--duration", "120", "--out-dir", "out", "--json", "--quiet")
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert s["segments"] > 0 and s["frames_lost"] == 0 and (tmp_path / "out" / "summary.json").is_file()
    p = subprocess.run(
        [str(py), "-m", "gbe_filters.replay", "--help"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0 and "demo" in p.stdout, p.stderr


CHECKOUT_PROBE = """
import json, sys
# as after `pip install .` (no editable finder): the current directory, the checkout, comes first
sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in str(getattr(f, "__module__", ""))]
import gbe_filters.drivers.csv_log, gbe_filters.replay.cli
from gbe_filters.replay import ReplayConfig
print(json.dumps([gbe_filters.__file__, gbe_filters.drivers.__file__, gbe_filters.replay.cli.__file__]))
"""


def test_python_started_in_the_checkout_finds_drivers_and_replay():
    """After `pip install .`, Python run from the repository root imports ./gbe_filters, which has no
    drivers/ or replay/ inside: `import gbe_filters.replay` was a ModuleNotFoundError there."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    p = subprocess.run(
        [sys.executable, "-c", CHECKOUT_PROBE], cwd=ROOT, capture_output=True, text=True, timeout=120, env=env
    )
    assert p.returncode == 0, p.stderr
    core, drivers, cli = (Path(x) for x in json.loads(p.stdout))
    assert core == ROOT / "gbe_filters" / "__init__.py"
    assert drivers == ROOT / "drivers" / "__init__.py" and cli == ROOT / "replay" / "cli.py"
