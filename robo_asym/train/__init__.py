"""The training loop: stepping, replay, updates, evaluation, checkpoints, metrics."""
