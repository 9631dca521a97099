"""Every method trains end to end on the cheap task family, from one config field (in process: the Ray
runtime is the same session, tests/test_local.py and tests/test_runtime.py)."""

import pytest

from sami_ray.config import load_config

TINY_PENDULUM = [
    "env.family=Pendulum",
    "env.eval_splits=[]",
    "algo.total_env_steps=1600",
    "algo.learning_starts=800",
    "algo.train_every=100",
    "algo.gradient_steps=8",
    "sac.hidden=[32,32]",
    "encoder.hidden=16",
    "contrast.k=8",
    "contrast.window=32",
    "replay.batch_trajectories=8",
    "replay.window=16",
    "replay.burn_in=16",
    "runtime.num_workers=1",
    "runtime.envs_per_worker=4",
    "log.progress=false",
    "runtime.backend=inprocess",  # the Ray runtime's twin (tests/test_local.py): each method's maths, not Ray
]


@pytest.mark.timeout(300)
@pytest.mark.parametrize(
    "method, form",
    [
        ("sac", "nce"),
        ("tesac", "nce"),
        ("ccm", "infonce"),
        ("satesac", "nce"),
        ("saccm", "infonce"),
        ("satesac", "infonce"),
        ("rnn_sac", "nce"),
        ("pearl", "nce"),
    ],
)
def test_method_trains_end_to_end(tmp_path, method, form):
    from sami_ray.runtime.driver import run

    cfg = load_config(
        None,
        TINY_PENDULUM
        + [f"algo.method={method}", f"contrast.form={form}", f"log.root={tmp_path}", f"log.name={method}-{form}"],
    )
    summary = run(cfg, eval_episodes=0)
    c, metrics = summary["counters"], summary["learner"]
    assert summary["status"] == "completed"
    assert c["updates"] == ((1600 - 800) // 100 + 1) * 8
    assert all(v == v for v in metrics.values() if isinstance(v, float))  # no NaN
    assert ("encoder_td" in metrics) == (method != "sac")
    assert ("contrastive" in metrics) == (method in ("ccm", "satesac", "saccm"))
    assert ("kl" in metrics) == (method == "pearl")
