"""Which code a run trained on: the git commit of the checkout the package is imported from.

A run that spans sittings can train on several commits; each sitting's summary (and its first line in
``train.log``) names its own, so a reproduction's index can say which runs trained on which code. Where
the package does not sit in a git checkout (an installed wheel, a Ray job's copy without ``.git``) the
commit is None.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(PACKAGE), *args], capture_output=True, text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def code_version() -> dict:
    """``{"commit": <sha> or None, "dirty": whether tracked files differ from it}``."""
    commit = _git("rev-parse", "HEAD")
    if not commit:
        return {"commit": None, "dirty": None}
    status = _git("status", "--porcelain", "--untracked-files=no", "--", str(PACKAGE))
    return {"commit": commit, "dirty": bool(status)}
