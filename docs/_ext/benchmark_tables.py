"""Sphinx extension: the Benchmarks page's tables, generated from ``benchmarks/results.json``.

``python -m benchmarks`` writes the JSON (``{"machine": {...}, "quick": bool, "results": [...]}``,
each result ``{"benchmark": NAME, "rows": [{"name": ..., <numbers>, "ratio"?, "goal"?}, ...],
"wall_s", "ran_at"?}``). At ``builder-inited`` this extension renders one Markdown table per
benchmark into ``docs/_generated/benchmark_tables.md`` (build output, not committed), which
``docs/benchmarks.md`` includes: the tables are those of the results file the docs are built with,
never copied by hand. The file is rewritten only when its text changes, so an unchanged JSON does not
rebuild the page.

Config: ``benchmark_results`` (path of the JSON; default ``benchmarks/results.json`` next to the
docs folder).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from sphinx.application import Sphinx
from sphinx.errors import ConfigError

OUTPUT = Path("_generated") / "benchmark_tables.md"

TITLES = {
    "bench_replay": "CAN log replay (`bench_replay`)",
    "estimators": "Online estimators (`bench_estimators`)",
    "kriging": "Kriging fit and S1-S5 training (`bench_kriging`)",
    "router": "Route queries (`bench_router`)",
    "router_trips": "Router trips, closed loop (`bench_router_trips`)",
    "fleet": "Fleet replay with Dask (`bench_fleet`)",
    "drives": "CSV driver on real drives (`bench_drives`)",
    "realdrives": "Learning from real drives (`bench_realdrives`)",
    "bench_vehicles": "Vehicle presets (`bench_vehicles`)",
    "bench_fastsim_leaf": "FASTSim Leaf as the plant (`bench_fastsim_leaf`)",
    "sumo": "SUMO plant (`bench_sumo`)",
}
"""Section titles by the results' ``benchmark`` key; an unknown key is shown as itself."""

_MD_SPECIAL = re.compile(r"([\\`*_\[\]<>|#~$])")


def _escape(text: str) -> str:
    """Markdown-escape a cell's text (names carry ``|``, ``*``, ``<=``, ``R^2`` ...)."""
    return _MD_SPECIAL.sub(r"\\\1", text)


def _number(v: float | int) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _values(row: dict) -> str:
    """Every numeric field of a row but the ratio, ``key value`` (as ``benchmarks/results.md``)."""
    parts = []
    for key, v in row.items():
        if key in ("name", "ratio", "goal"):
            continue
        if _is_number(v):
            parts.append(f"{key.replace('_per_', '/').replace('_', ' ')} {_number(v)}")
        elif isinstance(v, bool):
            parts.append(f"{key.replace('_', ' ')} {'yes' if v else 'no'}")
    return ", ".join(parts)


def render(data: dict) -> str:
    """The Markdown of every benchmark's table, in the order of the results file."""
    out: list[str] = []
    machine = data.get("machine", {})
    if machine:
        out.append("Machine of the run: " + ", ".join(f"{k} `{v}`" for k, v in machine.items()) + ".")
        out.append("")
    if data.get("quick"):
        out += [
            "```{warning}",
            "These results come from `python -m benchmarks --quick` (tiny smoke-test sizes): "
            "they are not figures of the library's speed.",
            "```",
            "",
        ]
    for res in data.get("results", []):
        name = str(res.get("benchmark", "?"))
        out.append(f"### {TITLES.get(name, _escape(name))}")
        out.append("")
        when = [f"wall time {res['wall_s']:.1f} s"] if _is_number(res.get("wall_s")) else []
        if res.get("ran_at"):
            when.append(f"ran {res['ran_at']} UTC")
        if res.get("quick"):
            when.append("quick sizes")
        if when:
            out += ["_" + ", ".join(when) + "._", ""]
        rows = res.get("rows", [])
        if not rows:
            out += ["(no rows)", ""]
            continue
        out.append("| measurement | values | ratio | goal |")
        out.append("|---|---|---|---|")
        for row in rows:
            ratio = f"{row['ratio']:.2f}×" if _is_number(row.get("ratio")) else ""
            goal = _escape(str(row["goal"])) if row.get("goal") is not None else ""
            out.append(
                f"| {_escape(str(row.get('name', '')))} | {_escape(_values(row))} | {ratio} | {goal} |"
            )
        out.append("")
    return "\n".join(out)


def write_tables(app: Sphinx) -> None:
    src = Path(app.config.benchmark_results or Path(app.srcdir).parent / "benchmarks" / "results.json")
    try:
        data = json.loads(src.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ConfigError(f"benchmark_tables: cannot read {src}: {exc}") from exc
    text = f"<!-- generated from {src.name} by docs/_ext/benchmark_tables.py; do not edit -->\n\n"
    text += render(data) + "\n"
    target = Path(app.srcdir) / OUTPUT
    target.parent.mkdir(exist_ok=True)
    if not target.exists() or target.read_text(encoding="utf-8") != text:
        target.write_text(text, encoding="utf-8")


def setup(app: Sphinx) -> dict:
    app.add_config_value("benchmark_results", "", "env", str)
    app.connect("builder-inited", write_tables)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
