"""Networks in plain PyTorch: no I/O, no Ray."""

from sami_ray.models.actor import TanhGaussianActor
from sami_ray.models.critic import TwinQ
from sami_ray.models.encoder import ContextEncoder, GaussianFactorEncoder, product_of_gaussians

__all__ = ["ContextEncoder", "GaussianFactorEncoder", "TanhGaussianActor", "TwinQ", "product_of_gaussians"]
