"""The maths never imports Ray: only sami_ray.runtime may."""
import subprocess
import sys
from pathlib import Path

PURE = ["sami_ray.config", "sami_ray.tasks", "sami_ray.models", "sami_ray.losses.sac",
        "sami_ray.losses.contrastive", "sami_ray.algo.learner", "sami_ray.algo.policy",
        "sami_ray.algo.rollout", "sami_ray.algo.specs", "sami_ray.replay", "sami_ray.eval.evaluate",
        "sami_ray.eval.targets", "sami_ray.eval.runs", "sami_ray.eval.store", "sami_ray.eval.stats",
        "sami_ray.eval.protocol", "sami_ray.eval.collect", "sami_ray.eval.report", "sami_ray.eval.figures",
        "sami_ray.eval.plots", "sami_ray.eval.render", "sami_ray.eval.commands",
        "sami_ray.checkpoint", "sami_ray.rundir", "sami_ray.ending", "sami_ray.replay.durable_replay",
        "sami_ray.runtime.schedule", "sami_ray.runtime.reporter", "sami_ray.runtime.dispatch",
        "sami_ray.runtime.parts", "sami_ray.runtime.session", "sami_ray.runtime.local"]


def test_pure_modules_import_without_ray():
    code = "import sys; sys.modules['ray'] = None\n" + "\n".join(f"import {m}" for m in PURE)
    subprocess.run([sys.executable, "-c", code], check=True)


def test_no_ray_import_outside_runtime():
    root = Path(__file__).resolve().parents[1] / "sami_ray"
    ray_free = {"schedule.py", "reporter.py", "dispatch.py", "parts.py", "session.py", "local.py"}
    offenders = [str(p) for p in root.rglob("*.py") if ("runtime" not in p.parts or p.name in ray_free)
                 and any(line.strip().startswith(("import ray", "from ray")) for line in p.read_text().splitlines())]
    assert offenders == []
