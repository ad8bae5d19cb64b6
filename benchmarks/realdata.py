"""Where the real data are: networks (``$GBE_REALDATA_NETS`` or ``../shared/realdata/nets``) and drives
(``$GBE_REALDATA/drives`` or ``../shared/realdata/drives``), next to the repository -- or next to its
main checkout when this is a ``git worktree``."""

from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def realdata_dir() -> Path:
    """``$GBE_REALDATA``, else ``../shared/realdata`` beside the repository, or beside its main checkout
    when this is a ``git worktree`` (whose ``.git`` file says ``gitdir: MAIN/.git/worktrees/NAME``)."""
    env = os.environ.get("GBE_REALDATA")
    if env:
        return Path(env)
    here = ROOT.parent / "shared" / "realdata"
    git = ROOT / ".git"
    if not here.is_dir() and git.is_file():
        text = git.read_text(errors="replace").strip()
        if text.startswith("gitdir:"):
            return Path(text[len("gitdir:") :].strip()).resolve().parents[2].parent / "shared" / "realdata"
    return here


def drives_dir() -> Path:
    """The folder of the real long drives (CSV logs; it may not exist: benchmarks then skip)."""
    return realdata_dir() / "drives"


def nets_dir() -> Path:
    """The folder of the real SUMO networks (it may not exist: benchmarks then skip)."""
    env = os.environ.get("GBE_REALDATA_NETS")
    return Path(env) if env else ROOT.parent / "shared" / "realdata" / "nets"


def print_rows(res: dict) -> None:
    """Print a benchmark result's rows, one line each (``name: key value, ...``)."""
    for row in res["rows"]:
        vals = ", ".join(
            f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items() if k != "name"
        )
        print(f"{row['name']}{': ' + vals if vals else ''}")
