"""Synthetic skill data and a contrastive-only trainer for the context encoder (no env, no Ray).

Data. ``num_tasks`` tasks, each with two behaviours (skills) b in {0, 1} of different return:

    a_t     = (2b - 1) m v + sigma_a * eps              (behaviour = the sign of a small action mean)
    s_{t+1} = 0.7 s_t + G_k a_t + c_k + sigma_s * eps   (task-specific response G_k and drift c_k)
    r_t     = base_k + b + sigma_r * eps        (behaviour 1 earns one unit more per step than behaviour 0)

The encoder reads the same (a_{t-1}, s_t) stream as the RL path (a_{-1} = 0). Trajectories go into the
real ``TrajectoryReplay`` and contrastive batches come from its real samplers (``one`` = SaNCE,
``env_diff`` = CCM), so the training below differs from ``Learner`` only in having no SAC term.

Trainer. ``ContrastiveTrainer`` is the learner's contrastive step alone, through the same functions
(``encoder_contrastive_loss``, ``optimiser_step``, ``polyak_``): queries from the online encoder on the
positives, keys from a momentum copy Polyak-averaged every step with ``encoder_tau``, the step scaled
by ``contrastive_weight``. ``final_step_only`` keeps just the last
valid step of each trajectory, so an InfoNCE row has exactly K = 1 + (negative trajectories) samples.

Scores. ``silhouette`` (Euclidean on L2-normalised embeddings, i.e. the geometry the cosine loss sees)
and ``nearest_centroid_accuracy`` (leave-one-out), both numpy only.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch

from sami_ray.algo.optim import adam, optimiser_step, polyak_
from sami_ray.config import config_from_dict
from sami_ray.losses.contrastive import (
    contrastive_embeddings,
    contrastive_weight,
    encoder_contrastive_loss,
    infonce_loss,
)
from sami_ray.models.encoder import ContextEncoder
from sami_ray.replay.buffer import TrajectoryReplay
from sami_ray.types import ContrastBatch, EnvSpec, SequenceBatch, Trajectory


# ---- data ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SkillDataSpec:
    num_tasks: int = 4
    per_behaviour: int = 16  # trajectories per (task, behaviour)
    length: int = 12
    obs_dim: int = 4
    act_dim: int = 2
    action_offset: float = 0.3  # m: behaviours differ by 2m along v, under action noise sigma_a
    drift_scale: float = 0.3
    action_noise: float = 0.6
    state_noise: float = 0.1
    reward_noise: float = 0.3
    seed: int = 0


@dataclass
class SkillData:
    spec: SkillDataSpec
    trajectories: list[Trajectory]
    task: np.ndarray  # [N]
    behaviour: np.ndarray  # [N] 1 = the high-return behaviour


def make_skill_data(spec: SkillDataSpec) -> SkillData:
    rng = np.random.default_rng(spec.seed)
    O, A, T = spec.obs_dim, spec.act_dim, spec.length
    v = np.ones(A) / np.sqrt(A)  # action direction
    gains = rng.normal(0.0, 0.6, (spec.num_tasks, O, A))  # task responses G_k
    drifts = rng.normal(0.0, spec.drift_scale, (spec.num_tasks, O))  # task drifts c_k
    base = rng.uniform(-0.5, 0.5, spec.num_tasks)  # task reward offsets
    trajs, tasks, behaviours = [], [], []
    for k in range(spec.num_tasks):
        for b in (0, 1):
            for _ in range(spec.per_behaviour):
                obs = np.zeros((T + 1, O))
                obs[0] = spec.state_noise * rng.standard_normal(O)
                acts = (2 * b - 1) * spec.action_offset * v + spec.action_noise * rng.standard_normal((T, A))
                for t in range(T):
                    obs[t + 1] = (
                        0.7 * obs[t] + gains[k] @ acts[t] + drifts[k] + spec.state_noise * rng.standard_normal(O)
                    )
                rewards = base[k] + b + spec.reward_noise * rng.standard_normal(T)
                trajs.append(
                    Trajectory(
                        obs=obs.astype(np.float32),
                        actions=acts.astype(np.float32),
                        rewards=rewards.astype(np.float32),
                        terminated=False,
                        task_id=k,
                        policy_version=0,
                        lstm_states=np.zeros((0, 2, 0), np.float32),
                    )
                )
                tasks.append(k)
                behaviours.append(b)
    return SkillData(spec, trajs, np.asarray(tasks), np.asarray(behaviours))


def make_replay(
    data: SkillData, hidden: int, sampler: str, k: int, n_neg: int, seed: int = 0
) -> tuple[TrajectoryReplay, np.ndarray]:
    """A TrajectoryReplay holding every trajectory (zero acting-time LSTM state at t=0), and the slot of each."""
    s = data.spec
    cfg = config_from_dict(
        {
            "algo": {"method": "satesac"},
            "encoder": {"hidden": hidden},
            "contrast": {"sampler": sampler, "k": k, "negative_ratio": n_neg / k, "window": 0},
            "replay": {
                "capacity_per_task": 2 * s.per_behaviour,
                "capacity_bytes": 1 << 34,
                "batch_mode": "full",
                "batch_trajectories": 8,
                "window": s.length,
                "burn_in": 0,
                "state_stride": s.length,
            },
        }
    )
    env = EnvSpec(s.obs_dim, s.act_dim, (-1.0,) * s.act_dim, (1.0,) * s.act_dim, s.num_tasks, s.length)
    replay = TrajectoryReplay(cfg, env, seed)
    zero_state = np.zeros((1, 2, hidden), np.float32)
    slots = np.asarray([replay.add(t._replace(lstm_states=zero_state)) for t in data.trajectories])
    return replay, slots


# ---- training -----------------------------------------------------------------------------------
def to_tensors(batch: SequenceBatch) -> SequenceBatch:
    return SequenceBatch(*(torch.as_tensor(np.asarray(x)) for x in batch))


def last_step_mask(mask: torch.Tensor) -> torch.Tensor:
    """[B, W] valid mask -> a mask with only each row's last valid step (idempotent)."""
    mask = mask.bool()
    last = mask.shape[1] - 1 - mask.flip(1).long().argmax(1)
    out = torch.zeros_like(mask)
    out[torch.arange(mask.shape[0]), last] = True
    return out & mask


class ContrastiveTrainer:
    """The learner's contrastive step alone: the same loss function, optimiser step and Polyak update."""

    def __init__(
        self,
        in_dim: int,
        hidden: int = 32,
        context_dim: int = 6,
        form: str = "nce",
        temperature: float = 0.1,
        weight_rule: str = "return_gap",
        weight_coef: float = 1.0,
        lr: float = 1e-3,
        encoder_tau: float = 0.05,
        key_projection: bool = False,
        final_step_only: bool = False,
        seed: int = 0,
    ):
        torch.manual_seed(seed)
        self.encoder = ContextEncoder(in_dim, hidden, context_dim, key_projection)
        self.encoder_target = copy.deepcopy(self.encoder).requires_grad_(False)
        self.opt = adam(self.encoder.parameters(), lr)
        self.form, self.temperature = form, temperature
        self.weight_rule, self.weight_coef = weight_rule, weight_coef
        self.encoder_tau = encoder_tau
        self.step_mask = last_step_mask if final_step_only else None

    def loss(self, cb: ContrastBatch) -> tuple[torch.Tensor, float]:
        loss = encoder_contrastive_loss(
            self.encoder, self.encoder_target, cb, self.form, self.temperature, self.step_mask
        )
        w = contrastive_weight(self.weight_rule, self.weight_coef, cb.positives.returns, cb.negatives.returns)
        return loss, w

    def step(self, cb: ContrastBatch) -> dict[str, float]:
        loss, w = self.loss(cb)
        if torch.isfinite(loss) and w > 0:
            optimiser_step(w * loss, self.opt)
        polyak_(self.encoder_target, self.encoder, self.encoder_tau)
        return {"loss": float(loss.detach()), "weight": w}

    @torch.no_grad()
    def infonce_estimate(self, cb: ContrastBatch) -> tuple[float, int]:
        """log K - InfoNCE loss on this draw with final-step embeddings (K = 1 + negative trajectories)."""
        q, kp, kn = contrastive_embeddings(self.encoder, self.encoder_target, cb)
        pm, nm = last_step_mask(cb.positives.mask), last_step_mask(cb.negatives.mask)
        k = 1 + int(nm.sum())
        return float(np.log(k) - float(infonce_loss(q, kp, kn, self.temperature, pm, pm, nm))), k

    @torch.no_grad()
    def embed(self, replay: TrajectoryReplay, slots: np.ndarray) -> np.ndarray:
        """Online-encoder context at the last step of each trajectory (the last one the loss uses)."""
        lengths = replay.storage.length[slots]
        b = to_tensors(replay.sequences(slots, np.zeros(len(slots), np.int64), int(lengths.max()), 0))
        ctx, _ = self.encoder(b.inputs, (b.init_h, b.init_c))
        return ctx[torch.arange(len(slots)), torch.as_tensor(lengths - 1)].numpy().astype(np.float64)


def train(trainer: ContrastiveTrainer, replay: TrajectoryReplay, steps: int) -> list[dict[str, float]]:
    log = []
    for _ in range(steps):
        cb = replay.sample_contrast()
        if cb is None:
            continue
        log.append(trainer.step(ContrastBatch(*(to_tensors(x) for x in cb))))
    return log


# ---- clustering scores (numpy) ------------------------------------------------------------------
def _normalise(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, np.float64)
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-12)


def silhouette(x: np.ndarray, labels: np.ndarray) -> float:
    """Mean silhouette (Rousseeuw 1987) on L2-normalised x; a point alone in its cluster scores 0."""
    x, labels = _normalise(x), np.asarray(labels)
    classes = np.unique(labels)
    if len(classes) < 2:
        raise ValueError("silhouette needs at least two clusters")
    d = np.sqrt(np.maximum(((x[:, None] - x[None]) ** 2).sum(-1), 0.0))
    onehot = labels[:, None] == classes[None]  # [N, C]
    sums, counts = d @ onehot, onehot.sum(0)
    own = onehot.argmax(1)
    n_own = counts[own] - 1
    a = np.where(n_own > 0, sums[np.arange(len(x)), own] / np.maximum(n_own, 1), 0.0)
    other = np.where(onehot, np.inf, sums / counts[None])
    b = other.min(1)
    s = np.where(n_own > 0, (b - a) / np.maximum(np.maximum(a, b), 1e-12), 0.0)
    return float(s.mean())


def nearest_centroid_accuracy(x: np.ndarray, labels: np.ndarray) -> float:
    """Leave-one-out nearest-centroid accuracy on L2-normalised x."""
    x, labels = _normalise(x), np.asarray(labels)
    classes = np.unique(labels)
    onehot = (labels[:, None] == classes[None]).astype(np.float64)
    sums, counts = onehot.T @ x, onehot.sum(0)  # [C, D], [C]
    own = onehot.argmax(1)
    cent = np.broadcast_to(sums, (len(x),) + sums.shape).copy()  # [N, C, D]
    cnt = np.broadcast_to(counts, (len(x), len(classes))).copy()
    cent[np.arange(len(x)), own] -= x
    cnt[np.arange(len(x)), own] -= 1
    cent = cent / np.maximum(cnt, 1)[..., None]
    dist = ((x[:, None] - cent) ** 2).sum(-1)
    dist[cnt == 0] = np.inf
    return float((dist.argmin(1) == own).mean())


def within_group_silhouette(x: np.ndarray, labels: np.ndarray, groups: np.ndarray) -> float:
    """Mean over groups (tasks) of the silhouette of ``labels`` (behaviours) inside each group."""
    return float(np.mean([silhouette(x[groups == g], labels[groups == g]) for g in np.unique(groups)]))
