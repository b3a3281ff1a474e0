"""One-process training cores: the replay store, the learner step, Algorithm 2's loop, checkpoints, eval."""
