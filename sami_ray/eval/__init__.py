"""Evaluation helpers without an environment or Ray: synthetic skill data, contrastive training, clustering scores."""
