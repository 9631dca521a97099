"""Small builders shared by tests: synthetic trajectories and tiny specs."""

import subprocess

import numpy as np

from sami_ray.config import Config, config_from_dict
from sami_ray.replay.buffer import TrajectoryReplay
from sami_ray.types import EnvSpec, Trajectory

# The networks and batches of the tests' tiny runs: small enough for a run of a few seconds on 2 cores.
TINY_MODEL = [
    "sac.hidden=[16,16]",
    "encoder.hidden=8",
    "contrast.k=4",
    "replay.batch_trajectories=4",
    "replay.window=16",
    "replay.burn_in=16",
]


def make_traj(
    task_id: int,
    rewards,
    obs_dim: int = 3,
    act_dim: int = 2,
    hidden: int = 4,
    stride: int = 4,
    terminated: bool = False,
    seed: int = 0,
) -> Trajectory:
    rng = np.random.default_rng(seed)
    rewards = np.asarray(rewards, np.float32)
    T = len(rewards)
    obs = np.arange(T + 1, dtype=np.float32)[:, None] + np.zeros((1, obs_dim), np.float32)  # obs[t] = t
    actions = (np.arange(T, dtype=np.float32)[:, None] + 0.5) * np.ones((1, act_dim), np.float32)
    n_states = -(-T // stride)
    states = rng.normal(size=(n_states, 2, hidden)).astype(np.float32) if hidden else np.zeros((0, 2, 0), np.float32)
    if hidden:
        states[0] = 0.0
    return Trajectory(obs, actions, rewards, terminated, task_id, 0, states)


def tiny_env(num_tasks=3, max_len=20, obs_dim=3, act_dim=2) -> EnvSpec:
    return EnvSpec(obs_dim, act_dim, (-1.0,) * act_dim, (1.0,) * act_dim, num_tasks, max_len)


def replay_config(
    hidden=4, stride=4, window=4, burn_in=4, sampler="one", k=4, batch_mode="window", capacity=10
) -> Config:
    """A validated config for a small replay; hidden 0 = plain SAC (no encoder, no contrastive draw)."""
    return config_from_dict(
        {
            "algo": {"method": "satesac" if hidden else "sac"},
            "encoder": {"hidden": max(hidden, 1)},
            "contrast": {"sampler": sampler if hidden else "none", "k": k, "window": 0},
            "replay": {
                "capacity_per_task": capacity,
                "capacity_bytes": 1 << 30,
                "batch_mode": batch_mode,
                "batch_trajectories": 8,
                "window": window,
                "burn_in": burn_in,
                "state_stride": stride,
            },
        }
    )


def make_replay(
    num_tasks=3,
    max_len=20,
    hidden=4,
    stride=4,
    window=4,
    burn_in=4,
    sampler="one",
    k=4,
    batch_mode="window",
    capacity=10,
    seed=0,
    obs_dim=3,
    act_dim=2,
) -> TrajectoryReplay:
    cfg = replay_config(hidden, stride, window, burn_in, sampler, k, batch_mode, capacity)
    return TrajectoryReplay(cfg, tiny_env(num_tasks, max_len, obs_dim, act_dim), seed)


def as_foreground_job() -> None:
    """``preexec_fn`` of a child that a test stops with SIGINT: the default Ctrl-C handling, as in a
    terminal's foreground job (a shell ignores SIGINT in its background jobs, and Python then keeps it
    ignored, so a suite started with ``&`` would otherwise never deliver the interrupt)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def poison_critic(run_dir) -> dict:
    """Sets every critic weight of the run's newest checkpoint to inf (every TD loss from it is
    non-finite); returns the checkpoint's state as saved."""
    import torch

    from sami_ray.checkpoint import list_checkpoints

    ckpt = list_checkpoints(run_dir)[-1] / "learner.pt"
    state = torch.load(ckpt, weights_only=True)
    for k in state["critic"]:
        state["critic"][k].fill_(float("inf"))
    torch.save(state, ckpt)
    return state


def sami(*args: str, cwd, timeout: float = 600) -> "subprocess.CompletedProcess":
    """``sami-ray *args`` as a user runs it: its own process, output captured."""
    import sys

    return subprocess.run(
        [sys.executable, "-m", "sami_ray.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=timeout
    )


def exit_and_stderr(argv: list[str], cwd, capsys, as_process: bool, timeout: float = 600) -> tuple[int, str]:
    """(exit code, stderr) of ``sami-ray *argv``: as a real process, or through the same entry point in
    this process (seconds cheaper: what bad-input cases beyond the first one need)."""
    if as_process:
        out = sami(*argv, cwd=cwd, timeout=timeout)
        return out.returncode, out.stderr
    from sami_ray.cli import main

    return main(list(argv)), capsys.readouterr().err


def wait_for(predicate, timeout: float, proc=None, what: str = "", poll: float = 0.5, seen=None):
    """Waits for an event (a file, a state): returns the predicate's first truthy value. Fails, saying
    what it waited for and what ``seen()`` shows (e.g. the process's log), once ``timeout`` seconds pass
    (generous: a slow box must never reach it) or once ``proc`` (a subprocess.Popen) has ended first."""
    import time

    def saw() -> str:
        return f"\n{seen()}" if seen else ""

    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if proc is not None:
            assert proc.poll() is None, f"the process ended (exit {proc.returncode}) before {what or predicate}{saw()}"
        assert time.monotonic() < deadline, f"no {what or predicate} after {timeout:.0f} s{saw()}"
        time.sleep(poll)
