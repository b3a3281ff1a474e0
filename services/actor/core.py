"""The actor core, without its bus: the rollout pool acting with the mixture, steps batched for sending."""

from __future__ import annotations

import time
from collections.abc import Mapping

import torch

from common.policy.act import LearnedPolicy
from common.rollout.episode import Step
from common.rollout.policy import Policy
from common.rollout.pool import EnvPool
from common.wire.messages import TransitionBatch
from services.actor.outbox import Outbox


class ActorCore:
    """Steps an EnvPool with a policy (the alpha mixture over the learner's newest weights), batching steps.

    Args:
        pool: the K env copies and the labelling expert.
        policy: what acts (a Mixture whose other policy is `learned`, or the expert alone).
        outbox: numbers, keeps and resends the batches.
        learned: the learned policy inside `policy`, whose weights `load_weights` swaps, or None.
        batch_size: transitions per batch.
    """

    def __init__(
        self,
        pool: EnvPool,
        policy: Policy,
        outbox: Outbox,
        learned: LearnedPolicy | None = None,
        batch_size: int = 64,
    ) -> None:
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.pool = pool
        self.policy = policy
        self.outbox = outbox
        self.learned = learned
        self.batch_size = batch_size
        self.steps = 0
        self.episodes = 0
        self._buffer: list[Step] = []

    def tick(self, now: float | None = None) -> list[TransitionBatch]:
        """One step of every env; the batches that became full, to send (nothing while the outbox is full)."""
        if self.outbox.full:
            return []
        now = time.monotonic() if now is None else now
        batches = []
        for step in self.pool.tick(self.policy):
            self._buffer.append(step)
            self.steps += 1
            self.episodes += step.last
            if len(self._buffer) == self.batch_size:
                batches.append(self.outbox.add(self._buffer, now))
                self._buffer = []
        return batches

    def load_weights(self, tensors: Mapping[str, torch.Tensor], version: int) -> None:
        """Swap in newer weights between ticks; older or equal versions are ignored."""
        if self.learned is None:
            raise ValueError("this actor has no learned policy to load weights into")
        if version <= self.learned.version:
            return
        self.learned.model.load_state_dict(dict(tensors))
        self.learned.version = version
