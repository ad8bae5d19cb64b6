"""Every command the README shows runs as shown (a README that shows a command is a promise).

The README's fenced blocks are run in order, in one working folder laid out like the repository
root (``gbe_filters/`` and ``../shared`` are links to the real ones): each ``bash`` block as one
``set -euo pipefail`` script, each ``python`` block as a script. A block that reads
``../shared/realdata`` skips when it is absent (CI has it). The first block -- the two install
commands -- is what ``.ci/run`` runs; the test checks that it runs them verbatim.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
SHARED = ROOT.parent / "shared"

FENCE = re.compile(r"^```(\w*)\n(.*?)^```\n", re.S | re.M)


def blocks(path: Path = README) -> list[tuple[str, str, int]]:
    """(language, text, first line number) of each fenced block of ``path``."""
    text = path.read_text()
    return [(m.group(1), m.group(2), text.count("\n", 0, m.start()) + 1) for m in FENCE.finditer(text)]


def runnable() -> list[tuple[str, str, int]]:
    return [b for b in blocks()[1:] if b[0] in ("bash", "python")]


def test_readme_starts_with_the_two_commands_ci_runs():
    text = README.read_text()
    lang, first, line = blocks()[0]
    assert text.index("```") < text.index("\n## "), "the README must start with its two commands"
    commands = first.strip().splitlines()
    assert lang == "bash" and len(commands) == 2, first
    assert commands[0].endswith("&& gbe demo") and commands[1].endswith("pytest -q")
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    for command in commands:
        assert any(line == command or line.startswith(command + " || exit 1") for line in ci), (
            f".ci/run does not run the README's command as written: {command}"
        )


def test_every_readme_block_is_run_here():
    """No block of another kind slips past the runner (toml and text blocks are not commands)."""
    kinds = {lang for lang, _, _ in blocks()[1:]}
    assert kinds <= {"bash", "python", "toml", "text", ""}, kinds
    assert runnable(), "the README shows commands"


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    """A folder laid out like the repository root, so that README paths resolve as written."""
    base = tmp_path_factory.mktemp("readme")
    work = base / "gbe-filters"
    work.mkdir()
    (work / "gbe_filters").symlink_to(ROOT / "gbe_filters")
    if SHARED.is_dir():
        (base / "shared").symlink_to(SHARED)
    return work


def run_env() -> dict[str, str]:
    bin_dir = str(Path(sys.executable).parent)  # this environment's gbe
    return {**os.environ, "MPLBACKEND": "Agg", "PATH": bin_dir + os.pathsep + os.environ.get("PATH", "")}


@pytest.mark.parametrize("block", runnable(), ids=lambda b: f"line{b[2]}-{b[0]}")
def test_readme_block_runs_as_shown(block, workdir):
    lang, text, line = block
    if "../shared/realdata" in text and not (SHARED / "realdata").is_dir():
        pytest.skip("needs ../shared/realdata")
    if lang == "bash":
        cmd = ["bash", "-c", "set -euo pipefail\n" + text]
    else:
        cmd = [sys.executable, "-c", text]
    p = subprocess.run(
        cmd, cwd=workdir, capture_output=True, text=True, timeout=900, env=run_env(), stdin=subprocess.DEVNULL
    )
    assert p.returncode == 0, f"README block at line {line} failed (exit {p.returncode}):\n{p.stderr[-3000:]}"
    assert "internal error" not in p.stderr and "Traceback" not in p.stderr, p.stderr[-3000:]


def _help_examples() -> list[str]:
    """The ``gbe route`` examples of its help that name a real network (not the batch one, which needs a file)."""
    from gbe_filters.replay import cmd_route

    lines = [ln.strip() for ln in (cmd_route.__doc__ or "").splitlines()]
    return [
        ln for ln in lines if ln.startswith("gbe route --net brunswick") and "--od" not in ln
    ]  # --od: a file


@pytest.mark.parametrize("example", _help_examples())
def test_the_route_help_examples_run_on_the_shared_braunschweig_net(example, capsys):
    """``gbe route --help`` showed ``--from -29718951#3``, an edge the shared Braunschweig net does not have."""
    from gbe_filters.replay.cli import main

    net = SHARED / "realdata" / "nets" / "brunswick.net.xml.gz"
    if not net.is_file():
        pytest.skip("needs ../shared/realdata")
    argv = example.split()[1:]
    argv[argv.index("--net") + 1] = str(net)
    argv = [a for a in argv if a != "--geojson" and not a.endswith(".json")] + ["--json"]
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    assert code == 0, err
    assert json.loads(out)["energy_j"] > 0
