"""What a job uploads (`sami-ray submit`): the project, without virtual environments (whatever their
name), `runs/` or what git ignores; an upload over Ray's limit is refused before anything is sent."""

import subprocess
import sys
from pathlib import Path

from sami_ray.runtime import jobs

ROOT = Path(__file__).resolve().parents[1]


def _checkout(tmp_path: Path) -> Path:
    """A git checkout holding two virtual environments with unusual names, an ignored data folder and
    run directories, each larger than Ray's limit (sparse files: no disk is used)."""
    repo = tmp_path / "repo"
    for d in ("env/lib", ".venv311/lib", "sub/tools-venv", "data", "runs/r", "sami_ray"):
        (repo / d).mkdir(parents=True)
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    (repo / ".gitignore").write_text("data/\n")
    (repo / "sami_ray" / "code.py").write_text("x = 1\n")
    for venv in ("env", ".venv311", "sub/tools-venv"):
        (repo / venv / "pyvenv.cfg").write_text("home = /usr/bin\n")
    for big in ("env/lib/big.so", ".venv311/lib/big.so", "sub/tools-venv/big", "data/big", "runs/r/big"):
        with open(repo / big, "wb") as f:
            f.truncate(150 << 20)
    return repo


def test_virtual_environments_runs_and_ignored_files_stay_out_of_the_upload(tmp_path):
    repo = _checkout(tmp_path)
    excludes = jobs.runtime_env(repo, requirements=False)["excludes"]
    assert {"/env/", "/.venv311/", "/sub/tools-venv/", "/data/", "/runs/"} <= set(excludes), excludes
    sizes = jobs.upload_sizes(repo, excludes)  # Ray's own walk over what is left
    assert set(sizes) == {"sami_ray", ".gitignore"} and sum(sizes.values()) < 1 << 20, sizes


def test_an_upload_over_rays_limit_is_one_line_naming_the_largest_folder_before_sending(tmp_path):
    repo = _checkout(tmp_path)
    (repo / "assets").mkdir()
    with open(repo / "assets" / "video.bin", "wb") as f:
        f.truncate(120 << 20)
    # no head listens at this address: the refusal comes before any connection
    cmd = [sys.executable, "-m", "sami_ray.cli", "submit", "--address", "http://127.0.0.1:9", "--working-dir"]
    done = subprocess.run(
        [*cmd, str(repo), "--no-requirements", "--", "true"], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert done.returncode == 2, done.stderr
    (line,) = done.stderr.strip().splitlines()
    assert line.startswith("sami-ray submit: error: --working-dir") and "assets (120 MiB)" in line, line
    assert "over Ray's 100 MiB" in line and "env" not in line.split("largest")[1], line


def test_this_checkout_uploads_well_under_the_limit():
    excludes = jobs.upload_excludes(ROOT)
    assert sum(jobs.upload_sizes(ROOT, excludes).values()) < jobs.UPLOAD_LIMIT / 2
