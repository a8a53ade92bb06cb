"""One run: building it from the gin configuration, the training loops, replay, evaluation
(C29), checkpoints and run records."""
