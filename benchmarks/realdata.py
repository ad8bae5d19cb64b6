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


def skipped(benchmark: str, folder: Path) -> dict:
    """The result of a benchmark whose real data are not at ``folder``."""
    return {
        "benchmark": benchmark,
        "skipped": f"no real data at {folder} (set GBE_REALDATA)",
        "rows": [{"name": f"skipped: no real data at {folder}"}],
    }


def bench_main(run, doc: str, quick_help: str = "", after=None) -> None:
    """``python benchmarks/bench_X.py [--quick] [--json]``: run ``run(quick)`` and print its rows (or JSON);
    ``after(result)`` prints more below the rows."""
    import argparse
    import json

    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=quick_help or None)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    res = run(quick=args.quick)
    if args.json:
        print(json.dumps(res, indent=1, default=float))
        return
    print_rows(res)
    if after is not None:
        after(res)
