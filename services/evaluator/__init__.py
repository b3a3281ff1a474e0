"""The evaluator service: the learner's policy versions on held-out test episodes, scores and MCAP logs."""
