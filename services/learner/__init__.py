"""The learner service: replay samples in, versioned weights out, checkpoints in its folder."""
