"""InstructioNet services: actor, replay, learner and evaluator main loops."""
