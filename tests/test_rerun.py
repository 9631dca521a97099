"""A sweep's or search's setup: an error while Tune creates a trial is one line naming the trial, and a
rerun of an experiment runs exactly the grid it is given (never another one it restored)."""

import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
QUICKSTART = ROOT / "configs" / "quickstart.yaml"


def _cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sami_ray.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


def test_an_error_in_a_trials_resource_request_is_one_line_naming_the_trial(tmp_path):
    """Each search field's values are checked on their own before Ray starts; a combination of them that
    is invalid (a burn-in that is no multiple of the state stride) fails while Tune creates the trial."""
    search = tmp_path / "search.yaml"
    search.write_text(
        yaml.safe_dump({"space": {"replay.state_stride": {"choice": [12]}, "replay.burn_in": {"choice": [16]}}})
    )
    base = ["replay.burn_in=24", "replay.window=24", "replay.state_stride=8", f"log.root={tmp_path}/out"]
    done = _cli("tune", "--config", str(QUICKSTART), "--search", str(search), *[a for b in base for a in ("--set", b)])
    assert done.returncode == 2, done.stderr[-3000:]
    (line,) = done.stderr.strip().splitlines()[-1:]
    assert "Traceback" not in done.stderr, done.stderr[-3000:]
    assert line.startswith(f"sami-ray: error: {search}: trial replay."), line
    named, error = line.split(": trial ")[1].split(": ", 1)
    assert set(named.split(", ")) == {"replay.state_stride=12", "replay.burn_in=16"}, line
    assert error.startswith("replay.burn_in=16 must be a multiple of replay.state_stride=12"), line
