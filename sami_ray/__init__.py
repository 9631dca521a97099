"""sami-ray: Skill-aware Mutual Information (SaMI) with the SaNCE estimator on a Ray actor-learner runtime."""
__version__ = "0.1.0"
