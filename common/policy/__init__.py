"""The InstructioNet policy: config and presets, the network, observation tensors, batches, losses, acting."""
