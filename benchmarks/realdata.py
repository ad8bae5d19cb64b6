"""Where the real networks are: ``$GBE_REALDATA_NETS`` or ``../shared/realdata/nets`` next to the repository."""

from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def nets_dir() -> Path:
    """The folder of the real SUMO networks (it may not exist: benchmarks then skip)."""
    env = os.environ.get("GBE_REALDATA_NETS")
    return Path(env) if env else ROOT.parent / "shared" / "realdata" / "nets"


def print_rows(res: dict) -> None:
    """Print a benchmark result's rows, one line each (``name: key value, ...``)."""
    for row in res["rows"]:
        vals = ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}"
                         for k, v in row.items() if k != "name")  # fmt: skip
        print(f"{row['name']}{': ' + vals if vals else ''}")
