#!/usr/bin/env python3
"""Build the bundled SUMO network ``gbe_filters/data/gbe_town.net.xml.gz`` (dev-time only).

"gbe town": a flat 6 x 6 grid of junctions 500 m apart (2.5 km x 2.5 km), a
100 km/h two-lane ring road on the boundary and interior streets of 30-70 km/h,
traffic lights where the interior arterials cross, and east of the town a hill
road: two 60 km/h roads from the ring junctions f1 and f3 up to a hilltop g2
(20 m above the town, ~2.8 % grade each way, shape points every 100 m with z),
so that routes can climb and regenerate downhill.  124 directed edges.  Also
writes ``gbe_town.routes.json``: the default route, a 33 km loop over every
street class of the flat town (>= 65 segments of 500 m; the "bundled flat
network" run of the SUMO plant check), and a loop over the hill.

Reproduce with ``python scripts/make_bundled_net.py`` (needs eclipse-sumo's
``netconvert`` on PATH or next to the Python interpreter; ``pip install
eclipse-sumo``).  Nothing here runs at run time: the package ships the output.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

COLS = "abcdef"
N = 6
SPACING_M = 500.0
ROW_SPEED_KMH = [100, 30, 70, 50, 40, 100]  # horizontal streets, by row index (y)
COL_SPEED_KMH = [100, 40, 50, 70, 30, 100]  # vertical streets, by column index (x)
HILL_TOP = {"id": "g2", "x": 3000.0, "y": 1000.0, "z": 20.0}
HILL_FEET = ("f1", "f3")
HILL_SPEED_KMH = 60
SHAPE_STEP_M = 100.0
TLS_ROWS = (2, 3)  # interior arterial rows whose interior crossings get traffic lights

# The default route: waypoint junctions, joined along grid lines.
DEFAULT_WAYPOINTS = [
    "a0",
    "f0",
    "f5",
    "a5",
    "a4",
    "f4",
    "f3",
    "a3",
    "a2",
    "f2",
    "f1",
    "a1",
    "a0",
    "b0",
    "b5",
    "c5",
    "c0",
    "d0",
    "d5",
    "e5",
    "e0",
    "a0",
]

HILL_WAYPOINTS = ["f0", "f1", "g2", "f3", "f5", "a5", "a0", "f0"]

DATA = Path(__file__).resolve().parents[1] / "gbe_filters" / "data"


def node_id(i: int, j: int) -> str:
    return f"{COLS[i]}{j}"


def shape(p0: tuple[float, float, float], p1: tuple[float, float, float]) -> str:
    """Straight 3-D shape with a point every SHAPE_STEP_M (z linear between the ends)."""
    k = max(1, int(math.hypot(p1[0] - p0[0], p1[1] - p0[1]) // SHAPE_STEP_M))
    pts = [tuple(a + s / k * (b - a) for a, b in zip(p0, p1, strict=True)) for s in range(k + 1)]
    return " ".join(f"{x:.1f},{y:.1f},{z:.2f}" for x, y, z in pts)


def edge_xml(eid: str, a: str, b: str, speed: float, lanes: int, shp: str) -> str:
    prio = int(round(speed * 3.6 / 10))
    return (
        f'  <edge id="{eid}" from="{a}" to="{b}" priority="{prio}" numLanes="{lanes}" '
        f'speed="{speed:.4f}" shape="{shp}"/>'
    )


def street(i0: int, j0: int, i1: int, j1: int) -> tuple[float, int]:
    """Speed limit (m/s) and lane count of the street between two adjacent junctions."""
    if j0 == j1:  # horizontal, row j0
        kmh = ROW_SPEED_KMH[j0]
    else:
        kmh = COL_SPEED_KMH[i0]
    return kmh / 3.6, (2 if kmh >= 100 else 1)


def write_plain(tmp: Path) -> tuple[Path, Path]:
    xyz = {}
    nodes = ['<nodes version="1.20">']
    for i in range(N):
        for j in range(N):
            x, y = i * SPACING_M, j * SPACING_M
            xyz[node_id(i, j)] = (x, y, 0.0)
            interior = 0 < i < N - 1 and 0 < j < N - 1
            kind = "traffic_light" if interior and j in TLS_ROWS else "priority"
            nodes.append(f'  <node id="{node_id(i, j)}" x="{x:.1f}" y="{y:.1f}" z="0.00" type="{kind}"/>')
    top = HILL_TOP
    xyz[top["id"]] = (top["x"], top["y"], top["z"])
    nodes.append(
        f'  <node id="{top["id"]}" x="{top["x"]:.1f}" y="{top["y"]:.1f}" z="{top["z"]:.2f}" type="priority"/>'
    )
    nodes.append("</nodes>")
    edges = ['<edges version="1.20">']
    for i in range(N):
        for j in range(N):
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                i1, j1 = i + di, j + dj
                if not (0 <= i1 < N and 0 <= j1 < N):
                    continue
                speed, lanes = street(min(i, i1), min(j, j1), max(i, i1), max(j, j1))
                a, b = node_id(i, j), node_id(i1, j1)
                edges.append(edge_xml(a + b, a, b, speed, lanes, shape(xyz[a], xyz[b])))
    for foot in HILL_FEET:
        for a, b in ((foot, top["id"]), (top["id"], foot)):
            edges.append(edge_xml(a + b, a, b, HILL_SPEED_KMH / 3.6, 1, shape(xyz[a], xyz[b])))
    edges.append("</edges>")
    nod, edg = tmp / "town.nod.xml", tmp / "town.edg.xml"
    nod.write_text("\n".join(nodes) + "\n")
    edg.write_text("\n".join(edges) + "\n")
    return nod, edg


def route_edges(waypoints: list[str]) -> list[str]:
    """Edges joining consecutive waypoints along a grid line."""
    out: list[str] = []
    for a, b in zip(waypoints[:-1], waypoints[1:], strict=True):
        if HILL_TOP["id"] in (a, b):  # the hill roads are single edges
            out.append(a + b)
            continue
        ia, ja, ib, jb = COLS.index(a[0]), int(a[1:]), COLS.index(b[0]), int(b[1:])
        if ia != ib and ja != jb:
            raise SystemExit(f"waypoints {a} -> {b} are not on one grid line")
        di, dj = (ib > ia) - (ib < ia), (jb > ja) - (jb < ja)
        i, j = ia, ja
        while (i, j) != (ib, jb):
            out.append(node_id(i, j) + node_id(i + di, j + dj))
            i, j = i + di, j + dj
    return out


def find_netconvert() -> str:
    exe = shutil.which("netconvert") or str(Path(sys.executable).parent / "netconvert")
    if not Path(exe).exists():
        raise SystemExit("netconvert not found: pip install eclipse-sumo")
    return exe


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out-dir", type=Path, default=DATA)
    args = ap.parse_args()
    args.out_dir.mkdir(parents=True, exist_ok=True)
    net = args.out_dir / "gbe_town.net.xml.gz"
    with tempfile.TemporaryDirectory() as td:
        nod, edg = write_plain(Path(td))
        cmd = [
            find_netconvert(),
            "--node-files",
            str(nod),
            "--edge-files",
            str(edg),
            "--output-file",
            str(net),
            "--no-turnarounds",
            "--offset.disable-normalization",
            "--tls.default-type",
            "static",
            "--tls.cycle.time",
            "60",
            "--no-warnings",
            "--output.street-names",
            "false",
            "--precision",
            "2",
        ]
        subprocess.run(cmd, check=True)
    edges = route_edges(DEFAULT_WAYPOINTS)
    routes = {
        "net": net.name,
        "default": {
            "description": "34 km loop: ring road 100 km/h, then every interior street class (30-70 km/h)",
            "waypoints": DEFAULT_WAYPOINTS,
            "edges": edges,
            "nominal_length_m": len(edges) * SPACING_M,
        },
        "hill": {
            "description": "loop over the hill road east of the town (climb f1-g2, descent g2-f3) and the ring",
            "waypoints": HILL_WAYPOINTS,
            "edges": route_edges(HILL_WAYPOINTS),
        },
        "od_pairs": {
            "diagonal": {"from": "a0b0", "to": "f5e5"},
            "across": {"from": "a2b2", "to": "f3e3"},
            "over_hill": {"from": "f0f1", "to": "f3f4"},
        },
    }
    (args.out_dir / "gbe_town.routes.json").write_text(json.dumps(routes, indent=1) + "\n")
    print(f"wrote {net} ({net.stat().st_size} bytes) and gbe_town.routes.json ({len(edges)} edges)")


if __name__ == "__main__":
    main()
