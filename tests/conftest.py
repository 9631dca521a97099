import os
import signal

import pytest
from helpers import TINY_MODEL

os.environ.setdefault("RAY_DEDUP_LOGS", "0")
# A suite started in the background of a script (`... &`) inherits SIGINT ignored, and so would every
# command it starts; sami-ray rightly keeps an ignored SIGINT ignored, and the Ctrl-C tests would hang.
# With a handler here, the commands the tests start get the default again (exec resets handled signals).
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session")
def ray_session():
    """One real in-process Ray for the whole test session (2 CPUs, no dashboard)."""
    import ray

    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


# A tiny trained checkpoint of the cheap family, shared by the evaluation, report and render tests.
TINY_PENDULUM = [
    "env.family=Pendulum",
    "env.eval_splits=[train,extreme]",
    "algo.method=satesac",
    "algo.seed=3",
    "algo.total_env_steps=1200",
    "algo.learning_starts=400",
    "algo.train_every=100",
    "algo.gradient_steps=4",
    *TINY_MODEL,
    "encoder.context_dim=4",
    "runtime.envs_per_worker=4",
    "eval.episodes=1",
    "log.progress=false",
]


@pytest.fixture(scope="session")
def pendulum_run(ray_session, tmp_path_factory):
    """(run directory, training summary) of a 1200-step SaTESAC run whose final evaluation ran 1 episode per task."""
    from sami_ray.config import load_config
    from sami_ray.runtime.driver import run

    root = tmp_path_factory.mktemp("eval-runs")
    summary = run(load_config(None, TINY_PENDULUM + [f"log.root={root}", "log.name=pendulum-satesac-s3"]))
    assert summary["status"] == "completed"
    return root / "pendulum-satesac-s3", summary


# A tiny in-process run per method (no Ray: about 2 s each), shared by the agent, ONNX and dataset tests.
# Its final evaluation runs 2 episodes per task of two splits, so episodes sit at many row positions.
TINY_METHOD_RUN = [
    "env.family=Pendulum",
    "env.eval_splits=[train,extreme]",
    "algo.seed=3",
    "algo.total_env_steps=800",
    "algo.learning_starts=400",
    "algo.train_every=200",
    "algo.gradient_steps=2",
    *TINY_MODEL,
    "encoder.context_dim=4",
    "runtime.envs_per_worker=2",
    "runtime.backend=inprocess",
    "eval.episodes=2",
    "log.progress=false",
]


@pytest.fixture(scope="session")
def method_run(tmp_path_factory):
    """method -> the directory of its tiny trained run (trained on first request, once per session)."""
    from sami_ray.config import load_config
    from sami_ray.runtime.local import run

    root, done = tmp_path_factory.mktemp("method-runs"), {}

    def get(method: str):
        if method not in done:
            cfg = load_config(
                None, TINY_METHOD_RUN + [f"algo.method={method}", f"log.root={root}", f"log.name={method}"]
            )
            assert run(cfg)["status"] == "completed"
            done[method] = root / method
        return done[method]

    return get
