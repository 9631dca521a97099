"""One deterministic acting step of an agent as an ONNX graph, with the run's facts in its metadata.

Inputs (float32, leading batch dimension ``batch``): ``obs`` [batch, O]; what the method's encoder reads,
``prev_action`` [batch, A], ``prev_reward`` [batch] (rnn_sac, pearl), ``prev_obs`` [batch, O] and
``has_transition`` [batch] (pearl: 0 at an episode's first step, else 1); ``state`` [batch, 2, H]. Outputs:
``action`` [batch, A] (the mean action in the env's bounds) and ``state_out``, the next step's ``state``.
Plain SAC has ``obs`` in and ``action`` out only. At an episode's start every input but ``obs`` is zeros.

Exported by torch's dynamo exporter (``torch.onnx.export(..., dynamo=True)``) at opset :data:`OPSET`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch

from sami_ray.agent import Agent
from sami_ray.config import to_yaml

OPSET = 18


def config_digest(agent: Agent) -> str:
    """sha256 of the checkpoint's resolved config as YAML."""
    return hashlib.sha256(to_yaml(agent.config).encode()).hexdigest()


def _space(space) -> str:
    return json.dumps(
        {"shape": list(space.shape), "low": np.asarray(space.low).tolist(), "high": np.asarray(space.high).tolist()}
    )


def onnx_metadata(agent: Agent, step: torch.nn.Module) -> dict[str, str]:
    """What the file says about itself (``metadata_props``, strings)."""
    return {
        "sami_ray.method": agent.method,
        "sami_ray.family": agent.family,
        "sami_ray.env_id": agent.env_id,
        "sami_ray.observation_space": _space(agent.observation_space),
        "sami_ray.action_space": _space(agent.action_space),
        "sami_ray.feature_names": json.dumps(list(agent.feature_names)),
        "sami_ray.config_sha256": config_digest(agent),
        "sami_ray.checkpoint": agent.checkpoint.name,
        "sami_ray.inputs": json.dumps(list(step.input_names)),
        "sami_ray.outputs": json.dumps(list(step.output_names)),
        "sami_ray.state_shape": json.dumps([2, agent.policy.hidden]),
        "sami_ray.opset": str(OPSET),
    }


def example_inputs(agent: Agent, names: tuple[str, ...]) -> tuple[torch.Tensor, ...]:
    """Zeros of every input's shape for a batch of 2 (an exporter specialises a batch of 1)."""
    p = agent.policy
    shapes = {
        "obs": (2, p.obs_dim),
        "prev_action": (2, p.act_dim),
        "prev_reward": (2,),
        "prev_obs": (2, p.obs_dim),
        "has_transition": (2,),
        "state": (2, 2, p.hidden),
    }
    return tuple(torch.zeros(shapes[n]) for n in names)


@contextlib.contextmanager
def _quiet(logger: logging.Logger) -> Iterator[None]:
    """``logger`` at ERROR for the block: the exporter logs a line per torchvision operator it lacks."""
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def export_onnx(agent: Agent, out: Path) -> Path:
    """Writes ``out`` (through a temporary file beside it, renamed into place when complete)."""
    import onnx

    step = agent.policy.context.onnx_step(agent.policy.actor).eval()
    args = example_inputs(agent, step.input_names)
    batch = torch.export.Dim("batch")
    rest = tuple({0: batch} for _ in args[1:])
    tmp = out.with_name(f".{out.name}.tmp")
    try:
        with warnings.catch_warnings(), _quiet(logging.getLogger("torch.onnx")):
            warnings.simplefilter("ignore")  # the exporter's notes about torch internals, not about this graph
            torch.onnx.export(
                step,
                args,
                str(tmp),
                input_names=list(step.input_names),
                output_names=list(step.output_names),
                dynamic_shapes=({0: batch}, rest) if rest else ({0: batch},),
                opset_version=OPSET,
                dynamo=True,
                external_data=False,
                verbose=False,
            )
        model = onnx.load(str(tmp))
        onnx.helper.set_model_props(model, onnx_metadata(agent, step))
        onnx.save(model, str(tmp))
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return out
