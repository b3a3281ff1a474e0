"""The actor core, without its bus: the rollout pool acting with the mixture, steps batched for sending."""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch

from common.policy.act import LearnedPolicy
from common.policy.weights import check_version, load_into, policy_config, to_model
from common.rollout.episode import Step
from common.rollout.policy import ExpertPolicy, Mixture
from common.rollout.pool import EnvPool
from common.wire.messages import TransitionBatch, Weights
from services.actor.outbox import Outbox


@dataclass(frozen=True)
class Tick:
    """What one tick did: the steps taken (one per env) and the batches that became full, to send."""

    steps: list[Step]
    batches: list[TransitionBatch]


class ActorCore:
    """Steps an EnvPool with the alpha mixture over the learner's newest weights, batching steps.

    Until the first weights arrive the expert plays both sides of the mixture (its transitions carry
    policy version 0, and are labelled like any other). The first `Weights` build the learned policy
    (sampling its heads, as in the paper's training rollouts); later ones of a higher version are
    copied in between ticks, so every transition records the version that acted.

    Args:
        pool: the K env copies and the labelling expert.
        outbox: numbers, keeps and resends the batches.
        alpha: the expert's share of acting.
        unit: "step" (a coin per action, the paper) or "episode" (a coin per episode of each env).
        batch_size: transitions per batch.
        device: where the learned policy runs.
        warmup_steps: this actor's first steps are the expert's alone (the preset's
            `expert_warmup_frames`, counted per actor: N actors warm up on N times as many frames).
    """

    def __init__(
        self,
        pool: EnvPool,
        outbox: Outbox,
        *,
        alpha: float,
        unit: str = "step",
        batch_size: int = 64,
        device: torch.device | str = "cpu",
        warmup_steps: int = 0,
    ) -> None:
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.pool = pool
        self.outbox = outbox
        self.mixture = Mixture(alpha, ExpertPolicy(), unit=unit)
        self.alpha = alpha
        self.warmup_steps = warmup_steps
        self.learned: LearnedPolicy | None = None
        self.batch_size = batch_size
        self.device = torch.device(device)
        self.steps = 0
        self.episodes = 0
        self._buffer: list[Step] = []

    @property
    def policy_version(self) -> int:
        """The version of the weights acting (0 before any arrived)."""
        return self.mixture.version

    def tick(self, now: float | None = None) -> Tick:
        """One step of every env (none while the outbox is full: backpressure)."""
        if self.outbox.full:
            return Tick([], [])
        now = time.monotonic() if now is None else now
        self.mixture.alpha = 1.0 if self.steps < self.warmup_steps else self.alpha
        steps = self.pool.tick(self.mixture)
        self.mixture.restart([slot for slot, step in enumerate(steps) if step.last])
        batches = []
        for step in steps:
            self._buffer.append(step)
            self.steps += 1
            self.episodes += step.last
            if len(self._buffer) == self.batch_size:
                batch = self.outbox.add(self._buffer, now)
                if batch is not None:
                    batches.append(batch)
                self._buffer = []
        return Tick(steps, batches)

    def check_offer(self, version: int) -> None:
        """Raise WireError ("version_ahead") for a weights version too far above the one acting."""
        check_version(None if self.learned is None else self.learned.version, version)

    def load_weights(self, weights: Weights) -> bool:
        """Swap in weights of a higher version (True), ignore older or equal ones (False).

        Weights of another policy config (a learner restarted with another preset) build a new model.

        Raises:
            WireError: ("bad_field") weights that do not fit their own config; ("version_ahead") a
                version far above the one acting (`check_version`).
        """
        if self.learned is not None and weights.policy_version <= self.learned.version:
            return False
        self.check_offer(weights.policy_version)
        if self.learned is None or policy_config(weights) != self.learned.model.config:
            self.learned = LearnedPolicy(to_model(weights, self.device), self.device, sample=True)
            self.mixture.other = self.learned
        else:
            load_into(self.learned.model, weights)
        self.learned.version = weights.policy_version
        return True
