"""One run: building it from the gin configuration, the training loops, replay, observation
normalization (C55), evaluation (C29), checkpoints and run records."""
