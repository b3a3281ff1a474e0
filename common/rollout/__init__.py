"""Rollouts: the Policy protocol (expert, random, alpha mixture), the Step record and run_episode."""
