"""Zero-shot evaluation over task sets (no Ray)."""
