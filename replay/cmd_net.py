"""``gbe net info NET``: what a SUMO network holds, before choosing places on it.

Prints the extent in network x/y (m) and, on nets with a projection, in
lon/lat (degrees), the counts of edges (in the file, open to cars), junctions,
connections and traffic lights, the strongly connected parts of the car
network (a route exists between any two edges of one part; the largest is
where places are safe to pick) with one edge near the middle of the largest
part, and what the elevation conditioning did::

    gbe net info brunswick.net.xml.gz
    gbe net info monaco.net.xml.gz --json

The net is read through the compiled cache (:mod:`gbe_filters.router.netcache`),
so this also prepares it for the ``gbe route`` calls that follow.
"""

from __future__ import annotations

import argparse

from .jsonout import dumps


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "net",
        help="inspect a SUMO network (extent, counts, connected parts)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    nsub = p.add_subparsers(dest="net_command", metavar="info", required=True)
    q = nsub.add_parser(
        "info",
        help="extent in x/y and lon/lat, counts, the largest connected part",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    q.add_argument("net", metavar="NET", help="SUMO .net.xml[.gz]")
    q.add_argument(
        "--vclass", default="passenger", help="vehicle class whose network is described (default passenger)"
    )
    q.add_argument("--no-cache", action="store_true", help="read the net afresh, without the compiled cache")
    q.add_argument("--json", action="store_true", help="print one JSON object")
    q.set_defaults(func=run)


def net_info(network) -> dict:
    """The facts of the module docstring as a JSON-ready dict."""
    import numpy as np
    from scipy.sparse.csgraph import connected_components

    xy = np.concatenate(network.shapes)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    ncomp, label = connected_components(network.csr(), directed=True, connection="strong")
    sizes = np.bincount(label)
    big = int(np.argmax(sizes))
    members = np.flatnonzero(label == big)
    centre = (lo + hi) / 2
    mid = members[int(np.argmin(np.hypot(*(network.midpoint_xy[members] - centre).T)))]
    rep = network.report
    out: dict = {
        "network": network.name,
        "vclass": rep.vclass,
        "edges_in_file": rep.edges_in_source,
        "edges": network.n_edges,
        "junctions": int(len(network.node_xy)),
        "connections": network.n_connections,
        "traffic_lights": len(network.signals),
        "total_length_km": round(float(network.length_m.sum()) / 1e3, 3),
        "extent_xy_m": {"x": [float(lo[0]), float(hi[0])], "y": [float(lo[1]), float(hi[1])]},
        "strongly_connected_parts": int(ncomp),
        "largest_part_edges": int(sizes[big]),
        "largest_part_share": round(float(sizes[big]) / network.n_edges, 4),
        "largest_part_central_edge": {
            "edge": network.edge_ids[int(mid)],
            "x": round(float(network.midpoint_xy[mid, 0]), 2),
            "y": round(float(network.midpoint_xy[mid, 1]), 2),
        },
        "elevation": None if rep.elevation is None else rep.elevation.to_dict(),
        "has_projection": network.geo is not None,
    }
    if network.geo is not None:
        lon, lat = network.geo.to_lonlat(xy[:, 0], xy[:, 1])
        out["extent_lonlat_deg"] = {
            "lon": [round(float(np.min(lon)), 6), round(float(np.max(lon)), 6)],
            "lat": [round(float(np.min(lat)), 6), round(float(np.max(lat)), 6)],
        }
        clon, clat = network.geo.to_lonlat(network.midpoint_xy[mid, 0], network.midpoint_xy[mid, 1])
        out["largest_part_central_edge"] |= {"lon": round(float(clon), 6), "lat": round(float(clat), 6)}
    return out


def run(args: argparse.Namespace) -> int:
    from gbe_filters.router.netcache import load_network

    network = load_network(args.net, vclass=args.vclass, use_cache=not args.no_cache)
    info = net_info(network)
    if args.json:
        print(dumps(info))
        return 0
    x, y = info["extent_xy_m"]["x"], info["extent_xy_m"]["y"]
    c = info["largest_part_central_edge"]
    print(f"{info['network']} (vClass {info['vclass']})")
    print(f"  extent x {x[0]:.1f} .. {x[1]:.1f} m, y {y[0]:.1f} .. {y[1]:.1f} m")
    if "extent_lonlat_deg" in info:
        lon, lat = info["extent_lonlat_deg"]["lon"], info["extent_lonlat_deg"]["lat"]
        print(f"  extent lon {lon[0]:.6f} .. {lon[1]:.6f}, lat {lat[0]:.6f} .. {lat[1]:.6f}")
    else:
        print("  no projection: give places as x,y (--from-xy)")
    print(
        f"  {info['edges']} edges open to {info['vclass']} of {info['edges_in_file']} in the file, "
        f"{info['total_length_km']:.1f} km; {info['junctions']} junctions, {info['connections']} connections, "
        f"{info['traffic_lights']} traffic lights"
    )
    print(
        f"  {info['strongly_connected_parts']} strongly connected parts; the largest has {info['largest_part_edges']} "
        f"edges ({100 * info['largest_part_share']:.1f} %)"
    )
    where = f"x,y {c['x']:.1f},{c['y']:.1f}" + (
        f"; lon,lat {c['lon']:.6f},{c['lat']:.6f}" if "lon" in c else ""
    )
    print(f"  an edge in its middle: {c['edge']} ({where})")
    e = info["elevation"]
    if e is not None and e.get("has_elevation"):
        print(
            f"  elevation: grades up to {100 * e['final_max_abs_grade']:.1f} % after conditioning "
            f"({e['spikes_removed']} spikes removed, {e['edges_changed']} edges changed)"
        )
    return 0
