"""A local-mode run listens where docs/clusters.md says it does ("What listens"), with token auth on: on
loopback only."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from listening import check_against_readme, readme_statement

ROOT = Path(__file__).resolve().parents[1]
# A tiny local-mode run; at its first checkpoint (every actor alive) it lists the listening sockets of
# its own process tree: the in-process Ray's servers and every worker are descendants of the driver.
SCRIPT = r"""
import json, os, sys
import psutil
sys.path.insert(0, sys.argv[2])
from listening import listening
from sami_ray.config import load_config
from sami_ray.runtime.driver import run

seen = []
def record(path, info):
    if not seen:
        pids = {os.getpid()} | {p.pid for p in psutil.Process().children(recursive=True)}
        seen.append(sorted(listening(pids)))
        from ray._private.authentication.authentication_utils import is_token_auth_enabled
        seen.append(is_token_auth_enabled())
cfg = load_config(None, ["env.family=Pendulum", "env.eval_splits=[]", "algo.method=tesac",
    "algo.total_env_steps=400", "algo.learning_starts=200", "algo.train_every=100", "algo.gradient_steps=1",
    "sac.hidden=[16,16]", "encoder.hidden=8", "runtime.envs_per_worker=1", "runtime.num_cpus=2",
    "log.checkpoint_every=200", "log.progress=false", f"log.root={sys.argv[1]}", "log.name=exposure"])
run(cfg, eval_episodes=0, on_checkpoint=record)
print("LISTENING " + json.dumps(seen))
"""


@pytest.mark.timeout(300)
def test_a_local_mode_run_listens_where_the_readme_says(tmp_path):
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(tmp_path), str(ROOT / "tests")],
        capture_output=True,
        text=True,
        timeout=280,
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    line = next(x for x in done.stdout.splitlines() if x.startswith("LISTENING "))
    seen, token_auth = json.loads(line[len("LISTENING ") :])
    seen = {tuple(x) for x in seen}
    assert token_auth is True
    assert ("gcs_server", "loopback") in seen and ("drivers, workers and actors", "loopback") in seen
    assert {where for _, where in seen} == {"loopback"}  # nothing reachable from another machine
    assert check_against_readme(seen, "local mode") == []
    stated = readme_statement()
    assert not stated["dashboard"]["local mode"] and not stated["Ray Client server"]["local mode"]
