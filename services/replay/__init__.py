"""The replay service: a durable, de-duplicating, rate-limited FIFO of transitions over the bus."""
