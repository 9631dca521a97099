"""sami-ray: Skill-aware Mutual Information (SaMI) with the SaNCE estimator on a Ray actor-learner runtime.

Importing the package registers the task families with gymnasium (``sami/<Family>-v0``), so that any
process can build them by id; from a process that has not imported sami_ray, use gymnasium's
``module:id`` form, ``gymnasium.make("sami_ray:sami/HalfCheetah-v0")``.
"""

__version__ = "0.1.0"

from sami_ray.tasks.registry import register_envs  # noqa: E402

register_envs()


def __getattr__(name: str):
    # ``sami_ray.load_agent`` is imported on first use: the agent sits above the package's low layers
    # (it builds a policy and reads checkpoints), and ``import sami_ray`` must stay light
    if name in ("load_agent", "Agent"):
        from sami_ray import agent

        return getattr(agent, name)
    raise AttributeError(f"module 'sami_ray' has no attribute {name!r}")
