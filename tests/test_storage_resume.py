"""An experiment on `log.storage` outlives the head's disk: an interrupted sweep resumes from there after
its local experiment directory (run directories included) is deleted, and `sami-ray fetch` brings its
results back; on a shared directory (`file://`) and on an S3-protocol server (moto's, on loopback)."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml
from helpers import as_foreground_job, wait_for
from ray_head import free_port
from s3_server import KEYS, S3Server

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "configs" / "sweeps" / "smoke.yaml"
QUICKSTART = ROOT / "configs" / "quickstart.yaml"
pytestmark = pytest.mark.timeout(600)
# Tune keeps the newest two checkpoints: one of the 2nd to 4th (of 11) is on the storage from the 2nd's
# report until the 6th's, however fast the box, and the trial still has 5 to go when it is stopped
LATER_CHECKPOINT = re.compile(r"/checkpoint_00000[1-3]/trial\.json$")


class Storage:
    """Where the experiment goes; ``paths()``: every file on it."""

    def has(self, suffix: str) -> bool:
        return any(p.endswith(suffix) for p in self.paths())

    def has_any(self, pattern: re.Pattern) -> bool:
        return any(pattern.search(p) for p in self.paths())


class FileStorage(Storage):
    def __init__(self, tmp_path: Path):
        self.shared = tmp_path / "shared"
        self.uri, self.env = f"file://{self.shared}", {}

    def paths(self) -> list[str]:
        return [str(p) for p in self.shared.glob("**/*")]

    def stop(self) -> None:
        pass


class S3Storage(Storage):
    """A bucket on an S3-protocol server on loopback; this process lists it with the endpoint given."""

    def __init__(self, tmp_path: Path):
        import pyarrow.fs as pafs

        self.server = S3Server("127.0.0.1", free_port(), "sami-results", tmp_path)
        self.uri, self.env = "s3://sami-results/shared", self.server.env
        self.fs = pafs.S3FileSystem(
            endpoint_override=self.server.endpoint,
            scheme="http",
            access_key=KEYS["AWS_ACCESS_KEY_ID"],
            secret_key=KEYS["AWS_SECRET_ACCESS_KEY"],
            region=KEYS["AWS_REGION"],
        )

    def paths(self) -> list[str]:
        import pyarrow.fs as pafs

        found = self.fs.get_file_info(pafs.FileSelector("sami-results/shared", recursive=True, allow_not_found=True))
        return [info.path for info in found]

    def stop(self) -> None:
        self.server.stop()


@pytest.fixture(params=["file", "s3"])
def storage(request, tmp_path):
    kind = {"file": FileStorage, "s3": S3Storage}[request.param](tmp_path)
    yield kind
    kind.stop()


def test_a_sweep_resumes_from_its_storage_after_its_local_directory_is_deleted(tmp_path, storage):
    fixed = {**yaml.safe_load(SMOKE.read_text())["set"], "algo.total_env_steps": 6000, "log.checkpoint_every": 600}
    grid = tmp_path / "grid.yaml"
    smoke = yaml.safe_load(SMOKE.read_text())
    grid.write_text(yaml.safe_dump({**smoke, "grid": {"algo.seed": [100]}, "set": fixed, "eval_episodes": 0}))
    root = tmp_path / "runs"
    cmd = [sys.executable, "-m", "sami_ray.cli", "sweep", "--config", str(QUICKSTART), "--grid", str(grid)]
    cmd += ["--name", "exp", "--set", f"log.root={root}", "--set", f"log.storage={storage.uri}"]
    env = {**os.environ, "PYTHONPATH": str(ROOT), **storage.env}
    out = tmp_path / "first.out"
    with out.open("w") as f:
        proc = subprocess.Popen(
            cmd, env=env, stdout=f, stderr=subprocess.STDOUT, start_new_session=True, preexec_fn=as_foreground_job
        )
    try:
        # a trial reports synchronously: its second checkpoint on the storage means Tune has processed
        # the first (it asked for the next result), so Tune's state holds a checkpoint when it is stopped
        wait_for(
            lambda: storage.has_any(LATER_CHECKPOINT),
            420,
            proc,
            "Tune's second checkpoint on the storage",
            seen=lambda: out.read_text()[-3000:],
        )
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, out.read_text()[-3000:]
    shutil.rmtree(root / "exp")  # the head's local experiment directory, run directories included
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=400)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    fetched = tmp_path / "fetched"
    assert storage.has("exp/index.parquet")  # the sweep's results landed on the storage
    fetch = [sys.executable, "-m", "sami_ray.cli", "fetch", f"{storage.uri}/exp", "--to", str(fetched)]
    got = subprocess.run(fetch, env=env, capture_output=True, text=True, timeout=120)
    assert got.returncode == 0, got.stderr[-2000:]
    (row,) = pd.read_parquet(fetched / "index.parquet").to_dict("records")
    assert row["status"] == "TERMINATED" and row["seed"] == 100, row
    summary = json.loads((fetched / "trials" / Path(row["run_dir"]).name / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["counters"]["env_steps"] == 6000, summary
    assert summary["learner"]["restored_from"]  # resumed from the checkpoint on the storage, not started over
    assert "the replay holds none of the" in (Path(row["run_dir"]) / "train.log").read_text()
