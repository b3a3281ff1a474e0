"""Assembly metrics: matching under one rigid transform, F1b, F1a, F1e and assembly edit distance."""
