"""A SIGINT while the command line is still importing (issue 26: a traceback in 3 of 24 runs)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# The signal arrives while gbe_filters.replay.cli is being imported: a finder on sys.meta_path
# sends it when that import starts (deterministic, unlike a timer in the first 0.1 s).
SCRIPT = textwrap.dedent(
    """
    import os, signal, sys

    SIG = getattr(signal, sys.argv[1])

    class Kill:
        def find_spec(self, name, path=None, target=None):
            if name == "gbe_filters.replay.cli":
                sys.meta_path.remove(self)
                os.kill(os.getpid(), SIG)
            return None

    sys.meta_path.insert(0, Kill())
    sys.argv = ["gbe", "vehicles"]
    from gbe_filters.replay.entry import main
    sys.exit(main())
    """
)


@pytest.mark.parametrize(("sig", "code"), [("SIGINT", 130), ("SIGTERM", 143)])
def test_a_signal_during_the_imports_exits_quietly(sig, code):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run(
        [sys.executable, "-c", SCRIPT, sig], capture_output=True, text=True, timeout=60, env=env, cwd=ROOT
    )
    assert r.returncode == code, r.stderr
    assert "Traceback" not in r.stderr and "KeyboardInterrupt" not in r.stderr


def test_the_console_script_is_the_entry_that_handles_signals_first():
    text = (ROOT / "pyproject.toml").read_text()
    assert 'gbe = "gbe_filters.replay.entry:main"' in text
