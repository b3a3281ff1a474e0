"""The bus layer: messages, their msgpack codec, key expressions, and the Bus (zenoh and in-process)."""
