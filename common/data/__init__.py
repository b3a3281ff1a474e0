"""Datasets: RC-k random construction and RC-Vehicles generators, shards of .mpd files and readers."""
