"""The online expert (paper Algorithm 1): best next action for any state, with cursor target masks."""
