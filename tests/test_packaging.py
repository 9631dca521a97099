"""Every runtime dependency is pinned exactly, and pyarrow to a version that does not unpickle IPC files."""
import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _requirements() -> list[str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras = [r for group in project["optional-dependencies"].values() for r in group]
    return project["dependencies"] + extras


def test_every_dependency_is_pinned_exactly():
    loose = [r for r in _requirements() if not re.fullmatch(r"[A-Za-z0-9_.\-\[\],]+==[0-9][0-9A-Za-z.+]*", r)]
    assert not loose, loose


def test_pyarrow_is_past_the_ipc_unpickling_fix():
    (pin,) = [r for r in _requirements() if r.startswith("pyarrow")]
    version = tuple(int(x) for x in pin.split("==")[1].split(".")[:3])
    assert version >= (14, 0, 1), pin  # CVE-2023-47248
