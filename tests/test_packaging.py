"""Every runtime dependency is pinned exactly, pyarrow to a version that does not unpickle IPC files, and
the lock files agree with those pins."""

import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _requirements() -> list[str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras = [r for group in project["optional-dependencies"].values() for r in group]
    return project["dependencies"] + extras


def test_every_dependency_is_pinned_exactly():
    # an exact pin, optionally for some platforms only (an environment marker after ";")
    loose = [
        r
        for r in _requirements()
        if not re.fullmatch(
            r"[A-Za-z0-9_.\-\[\],]+==[0-9][0-9A-Za-z.+]*(; [a-z_]+ == '[^']+'( and [a-z_]+ == '[^']+')*)?", r
        )
    ]
    assert not loose, loose


def test_pyarrow_is_past_the_ipc_unpickling_fix():
    (pin,) = [r for r in _requirements() if r.startswith("pyarrow")]
    version = tuple(int(x) for x in pin.split("==")[1].split(".")[:3])
    assert version >= (14, 0, 1), pin  # CVE-2023-47248


# Each lock file and the extras it was compiled for (CONTRIBUTING.md "Lock files" gives the commands).
LOCKS = {"requirements/lock.txt": [], "requirements/lock-dev.txt": ["dev"]}
# Out of the hashed locks so that the build (CPU or CUDA) stays the installer's choice.
UNLOCKED = {"torch"}


def _name(requirement: str) -> str:
    """The PEP 503 normalised project name of `name[extras]==version`."""
    return re.sub(r"[-_.]+", "-", re.split(r"[\[=<>!~; ]", requirement, maxsplit=1)[0]).lower()


def _pins(extras: list[str]) -> dict[str, str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    groups = [project["dependencies"]] + [project["optional-dependencies"][e] for e in extras]
    return {_name(r): r.split("==")[1].split(";")[0] for group in groups for r in group}


def _locked(lock: str) -> dict[str, str]:
    """name -> version of every entry of a pip-compile lock; each entry must carry its hashes."""
    entries = re.sub(r"\\\n", " ", (ROOT / lock).read_text()).splitlines()
    entries = [e.split(" #")[0].strip() for e in entries if e.strip() and not e.lstrip().startswith("#")]
    unhashed = [e for e in entries if "--hash=sha256:" not in e]
    assert not unhashed, f"{lock}: entries without hashes break pip's --require-hashes: {unhashed}"
    versions = [e.split()[0] for e in entries]
    names = [_name(v) for v in versions]
    assert len(set(names)) == len(names), f"{lock} lists a package twice: {sorted(versions)}"
    return {_name(v): v.split("==")[1] for v in versions}


@pytest.mark.parametrize("lock", sorted(LOCKS))
def test_the_lock_holds_every_pin_of_pyproject_at_its_version(lock):
    pins, locked = _pins(LOCKS[lock]), _locked(lock)
    differ = {n: (v, locked.get(n, "missing")) for n, v in pins.items() if n not in UNLOCKED and locked.get(n) != v}
    assert not differ, (
        f"{lock} does not match pyproject.toml (pin, lock): {differ}; regenerate it with the command in its header"
    )
    assert not UNLOCKED & set(locked), f"{lock} locks {UNLOCKED & set(locked)}, whose build is the installer's"
    # present only when pip-compile saw torch's CUDA build; that build's wheel pins them itself
    cuda = sorted(n for n in locked if re.match(r"(nvidia|cuda|triton)\b", n))
    assert not cuda, f"{lock} holds the CUDA build's packages {cuda}: compile it where pip finds the CPU build"


@pytest.mark.parametrize("lock", sorted(LOCKS))
def test_the_lock_header_and_contributing_give_the_same_regeneration_command(lock):
    header = re.search(r"^#    (pip-compile .*)$", (ROOT / lock).read_text(), re.M)
    assert header, f"{lock} has no pip-compile command in its header"
    assert header.group(1) in (ROOT / "CONTRIBUTING.md").read_text(), header.group(1)


def test_ray_jobs_install_the_runtime_lock_and_the_torch_pin():
    from ray._private.runtime_env.validation import parse_and_validate_pip

    from sami_ray.runtime import jobs

    pip = jobs.runtime_env(ROOT, requirements=True)["pip"]
    (torch,) = [
        r
        for r in tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
        if _name(r) == "torch"
    ]
    assert pip[-1] == torch, pip[-1]
    locked = _locked("requirements/lock.txt")
    assert {_name(e): e.split()[0].split("==")[1] for e in pip[:-1]} == locked
    assert all("--hash=sha256:" in e and "\n" not in e and "#" not in e for e in pip[:-1])
    # Ray de-duplicates the list before writing it to the job's requirements file: nothing may be lost
    assert parse_and_validate_pip(pip)["packages"] == pip
    assert "pip" not in jobs.runtime_env(ROOT, requirements=False)


def test_ci_installs_what_the_readme_test_command_installs():
    (command,) = [
        line
        for line in (ROOT / "README.md").read_text().splitlines()
        if line.endswith("&& python -m pytest -q --durations=40")
    ]
    installs = re.findall(r"pip install (.+?) &&", command)
    assert installs == ["-r requirements/lock-dev.txt", '-e ".[dev]"'], command
    ci = (ROOT / ".ci" / "run").read_text()
    at = [ci.find(f"pip install --quiet {i}\n") for i in installs]
    assert -1 not in at and at == sorted(at), (installs, at)
    assert command.rsplit("&& ", 1)[1] in ci.splitlines()  # and then runs exactly the README's test command
