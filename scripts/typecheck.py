"""Run mypy over the whole installed package ``gbe_filters``, reporting repository paths.

The source tree is not the import tree: ``drivers/`` installs as ``gbe_filters.drivers`` and
``replay/`` as ``gbe_filters.replay`` (setup.py's ``package_dir``), so mypy cannot be pointed at the
three folders directly. This script builds the import tree in a temporary directory out of symlinks::

    TMP/gbe_filters/<each entry of gbe_filters/>  -> <repo>/gbe_filters/<entry>
    TMP/gbe_filters/drivers                       -> <repo>/drivers
    TMP/gbe_filters/replay                        -> <repo>/replay

runs ``python -m mypy`` on ``TMP/gbe_filters`` with the repository's ``pyproject.toml``
(``[tool.mypy]``), rewrites the paths mypy prints back to repository paths
(``TMP/gbe_filters/drivers/x.py`` -> ``drivers/x.py``) and exits with mypy's exit code.

Usage: python scripts/typecheck.py [extra mypy arguments ...]
"""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
MAPPED = {"drivers": "drivers", "replay": "replay"}  # sub-package of gbe_filters -> repository folder


def build_tree(root: Path) -> Path:
    """The import tree of symlinks under ``root``; returns ``root/gbe_filters``."""
    pkg = root / "gbe_filters"
    pkg.mkdir()
    for entry in sorted((REPO / "gbe_filters").iterdir()):
        if entry.name in MAPPED or entry.name == "__pycache__":
            continue
        (pkg / entry.name).symlink_to(entry)
    for name, folder in MAPPED.items():
        (pkg / name).symlink_to(REPO / folder)
    return pkg


def repo_path(line: str, root: Path) -> str:
    """``line`` with the temporary tree's paths (absolute, or relative to ``root``) made repository paths."""
    line = line.replace(f"{root}/", "")  # absolute -> relative to the temporary root
    for name, folder in MAPPED.items():  # a relative path starts the line or follows a space or a quote
        line = re.sub(rf"(^|(?<=[\s\"'(])){re.escape(f'gbe_filters/{name}/')}", f"{folder}/", line)
    return line


def main(argv: list[str]) -> int:
    with tempfile.TemporaryDirectory(prefix="gbe-typecheck-") as tmp:
        root = Path(tmp).resolve()
        pkg = build_tree(root)
        command = [
            sys.executable,
            "-m",
            "mypy",
            "--config-file",
            str(REPO / "pyproject.toml"),
            *argv,
            "--cache-dir",
            str(REPO / ".mypy_cache"),
            pkg.name,
        ]
        # Run from the temporary root: mypy then imports gbe_filters from there (not an installed copy)
        # and prints paths relative to it.
        proc = subprocess.run(command, cwd=root, capture_output=True, text=True)
        for stream, text in ((sys.stdout, proc.stdout), (sys.stderr, proc.stderr)):
            for line in text.splitlines(keepends=True):
                stream.write(repo_path(line, root))
        return proc.returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
