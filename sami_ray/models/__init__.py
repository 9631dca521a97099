"""Networks in plain PyTorch: no I/O, no Ray."""
from sami_ray.models.actor import TanhGaussianActor
from sami_ray.models.critic import TwinQ
from sami_ray.models.encoder import ContextEncoder

__all__ = ["ContextEncoder", "TanhGaussianActor", "TwinQ"]
