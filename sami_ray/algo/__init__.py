"""Learner, policy and environment loop: plain PyTorch/numpy, no Ray."""
