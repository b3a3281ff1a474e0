"""The actor service: K env copies, the expert and the alpha mixture, sending labelled transitions."""
