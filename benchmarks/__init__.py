"""Benchmarks of gbe-filters; ``python -m benchmarks`` runs them all (see __main__)."""

from collections.abc import Callable


def script_main(run: Callable[[bool], dict], doc: str) -> None:
    """Command line of a benchmark run as a script: ``--quick`` (tiny sizes), ``--json`` (the whole result)."""
    import argparse
    import json

    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes (smoke test)")
    ap.add_argument("--json", action="store_true", help="print the result as JSON")
    a = ap.parse_args()
    res = run(a.quick)
    print(json.dumps(res, indent=1) if a.json else "\n".join(map(str, res["rows"])))
