"""Long fuzz run of the CAN input path (issue 7); the test suite runs a 100k-line version.

Rounds of mutated candump lines (every mutation kind of
``tests/fuzz_can_lib.py``) checked whole vs chunked and against python-can,
plus random byte blobs as logs, DBC files and profiles.  Prints the inputs
tried per kind and the crashes (any exception other than the documented
one-line errors); exit 1 if there was a crash.

Usage: python scripts/fuzz_can.py [--lines 2000000] [--blobs 2000] [--seed 0] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]


def main() -> int:
    import numpy as np
    from can_fixtures import log_text
    from fuzz_can_lib import base_lines, check_buffer, mutate_lines, structured_lines

    from gbe_filters.drivers.can_profile import load_dbcs, load_profile, parse_profile
    from gbe_filters.drivers.candump_parse import parse_lines
    from gbe_filters.errors import DbcError, ProfileError

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lines", type=int, default=2_000_000, help="mutated candump lines in total")
    ap.add_argument("--blobs", type=int, default=2000, help="random blobs per loader")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    valid = log_text(duration_s=120.0, dt=0.05).encode().splitlines()
    tried: dict[str, int] = {}
    outcomes: dict[str, int] = {}
    crashes: list[str] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        done = 0
        while done < args.lines:
            n = min(200_000, args.lines - done)
            lines, kinds = mutate_lines(base_lines(valid, n, rng), rng)
            for k, v in kinds.items():
                tried[f"line:{k}"] = tried.get(f"line:{k}", 0) + v
            try:
                out = check_buffer(b"\n".join(lines) + b"\n", int(rng.integers(1024, 1 << 20)), tmp, 200, rng)
                for k, v in out.items():
                    outcomes[k] = outcomes.get(k, 0) + v
            except Exception:  # a crash or a broken invariant: record it
                crashes.append(traceback.format_exc(limit=3))
            done += n
        profile_text = (ROOT / "gbe_filters" / "data" / "gbe-sim.toml").read_text()
        for _ in range(args.blobs):
            blob = rng.integers(0, 256, int(rng.integers(0, 4000)), dtype=np.uint8).tobytes()
            for kind in (
                "blob:log",
                "blob:structured_log",
                "blob:dbc",
                "blob:profile",
                "blob:mutated_profile",
            ):
                tried[kind] = tried.get(kind, 0) + 1
                try:
                    if kind == "blob:log":
                        parse_lines(blob, terminated=False)
                    elif kind == "blob:structured_log":
                        parse_lines(
                            b"\n".join(structured_lines(rng, int(rng.integers(1, 50)))), terminated=False
                        )
                    elif kind == "blob:dbc":
                        p = tmp / "f.dbc"
                        p.write_bytes(blob)
                        load_dbcs([p])
                    elif kind == "blob:profile":
                        parse_profile(blob.decode("utf-8", "replace"), "fuzz")
                    else:
                        i = int(rng.integers(0, len(profile_text)))
                        parse_profile(
                            profile_text[:i] + blob[:20].decode("latin-1") + profile_text[i + 3 :], "fuzz"
                        )
                        load_profile("gbe-sim")
                except (DbcError, ProfileError) as exc:
                    if "\n" in str(exc):
                        crashes.append(f"{kind}: multi-line error {exc!r}")
                except Exception:
                    crashes.append(f"{kind}: " + traceback.format_exc(limit=3))
    res = {
        "inputs_tried": tried,
        "line_outcomes": outcomes,
        "crashes": len(crashes),
        "seconds": time.perf_counter() - t0,
    }
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        for k, v in sorted(tried.items()):
            print(f"{k:28s} {v:>10d}")
        print("outcomes:", ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items())))
        print(f"crashes: {len(crashes)}  ({res['seconds']:.1f} s)")
    for c in crashes[:5]:
        print(c, file=sys.stderr)
    return 1 if crashes else 0


if __name__ == "__main__":
    sys.exit(main())
