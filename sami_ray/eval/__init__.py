"""Zero-shot evaluation over task sets and synthetic skill data for estimator studies (no Ray)."""
