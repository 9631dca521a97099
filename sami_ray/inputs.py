"""What a context encoder reads at step t, one row per step: built the same way by the acting policy
(one row per environment) and by the replay (a row per step of each stored sequence), so that the context
used online equals the one computed in training.

- ``action_obs``: (a_{t-1}, s_t), the reference's LSTM input.
- ``action_reward_obs``: (a_{t-1}, r_{t-1}, s_t), a recurrent SAC's input (RL² and Ni et al. 2022).
- ``transition``: (s_{t-1}, a_{t-1}, r_{t-1}, s_t, has_transition), PEARL's transition; the last column is 0
  at an episode's first step, where there is no transition yet (its factor must not count).

At an episode's first step the previous action, reward and observation are zeros.
"""

from __future__ import annotations

import numpy as np

INPUT_KINDS = ("action_obs", "action_reward_obs", "transition")


def input_dim(kind: str, obs_dim: int, act_dim: int) -> int:
    return {
        "action_obs": act_dim + obs_dim,
        "action_reward_obs": act_dim + 1 + obs_dim,
        "transition": 2 * obs_dim + act_dim + 2,
    }[kind]


def uses_previous_obs(kind: str) -> bool:
    return kind == "transition"


def uses_previous_reward(kind: str) -> bool:
    return kind != "action_obs"


def encoder_inputs(
    kind: str,
    obs: np.ndarray,
    prev_action: np.ndarray,
    prev_reward: np.ndarray | None = None,
    prev_obs: np.ndarray | None = None,
    has_prev: np.ndarray | None = None,
    *trailing: np.ndarray,
) -> np.ndarray:
    """The encoder's rows [..., input_dim] from arrays with the same leading shape: obs [..., O],
    prev_action [..., A], prev_reward [...], prev_obs [..., O]; ``has_prev`` [...] is False where a step
    begins its episode (the previous values there must already be zeros; for ``transition`` it also
    becomes the last column). ``trailing`` arrays are glued on after the row in the same copy (the
    acting LSTM cell reads its input and its h side by side)."""
    if kind == "action_obs":
        parts = [prev_action, obs]
    elif kind == "action_reward_obs":
        parts = [prev_action, prev_reward[..., None], obs]
    else:
        parts = [prev_obs, prev_action, prev_reward[..., None], obs, has_prev[..., None]]
    return np.concatenate(parts + list(trailing), axis=-1, dtype=np.float32)
