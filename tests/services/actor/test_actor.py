"""The actor core and outbox: numbered batches, kept until acked, resent with backoff; weights swapped."""

from __future__ import annotations

import pytest
import torch

from common.env.break_and_make import BreakAndMakeEnv
from common.policy.act import LearnedPolicy
from common.policy.config import preset
from common.policy.network import InstructioNet
from common.rollout.policy import ExpertPolicy, Mixture
from common.rollout.pool import EnvPool
from common.wire.messages import Ack
from services.actor.core import ActorCore
from services.actor.outbox import Outbox
from tests.fakes import FakeRenderer


def _pool(k: int = 2) -> EnvPool:
    return EnvPool([BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2") for _ in range(k)], seed=3)


def test_steps_become_numbered_batches_of_the_batch_size() -> None:
    outbox = Outbox("actor-1")
    core = ActorCore(_pool(), ExpertPolicy(), outbox, batch_size=6)
    sent = [b for _ in range(9) for b in core.tick(now=0.0)]  # 18 steps
    assert [b.seq for b in sent] == [0, 1, 2] and all(len(b.transitions) == 6 for b in sent)
    assert all(b.actor_run_id == "actor-1" for b in sent) and len(outbox) == 3 and core.steps == 18


def test_unacknowledged_batches_are_resent_with_backoff_until_acked() -> None:
    outbox = Outbox("actor-1", resend_after=1.0, max_backoff=4.0)
    core = ActorCore(_pool(1), ExpertPolicy(), outbox, batch_size=2)
    sent = [b for _ in range(4) for b in core.tick(now=0.0)]
    assert [b.seq for b in sent] == [0, 1]
    assert outbox.due(0.5) == []
    assert [b.seq for b in outbox.due(1.0)] == [0, 1]  # first resend after 1 s
    assert outbox.due(2.5) == [] and [b.seq for b in outbox.due(3.0)] == [0, 1]  # then 2 s
    assert outbox.ack(Ack("actor-1", 0, 2, False))
    assert not outbox.ack(Ack("actor-1", 0, 2, True))  # a second ack of the same batch
    assert not outbox.ack(Ack("actor-2", 1, 2, False))  # another actor run's ack
    assert [b.seq for b in outbox.due(7.0)] == [1] and [b.seq for b in outbox.due(11.0)] == [
        1
    ]  # capped at 4 s
    assert outbox.ack(Ack("actor-1", 1, 2, False)) and len(outbox) == 0 and outbox.acked == 2


def test_a_full_outbox_stops_stepping_and_loses_nothing() -> None:
    outbox = Outbox("actor-1", max_pending=2)
    core = ActorCore(_pool(1), ExpertPolicy(), outbox, batch_size=1)
    sent = [b for _ in range(5) for b in core.tick(now=0.0)]
    assert [b.seq for b in sent] == [0, 1] and core.steps == 2 and outbox.full
    outbox.ack(Ack("actor-1", 0, 1, False))
    assert [b.seq for b in core.tick(now=0.0)] == [2]


def test_newer_weights_are_swapped_in_between_ticks() -> None:
    torch.manual_seed(0)
    learned = LearnedPolicy(InstructioNet(preset("tiny")), sample=True, version=1)
    core = ActorCore(_pool(), Mixture(0.5, learned), Outbox("a"), learned=learned, batch_size=4)
    core.tick(now=0.0)
    newer = {k: torch.zeros_like(v) for k, v in learned.model.state_dict().items()}
    core.load_weights(newer, version=2)
    assert learned.version == 2 and all(
        float(v.abs().sum()) == 0 for v in learned.model.state_dict().values()
    )
    core.load_weights({k: torch.ones_like(v) for k, v in newer.items()}, version=2)  # not newer: ignored
    assert all(float(v.abs().sum()) == 0 for v in learned.model.state_dict().values())
    steps = [b for _ in range(4) for b in core.tick(now=0.0)]
    versions = [t.policy_version for b in steps for t in b.transitions]
    assert versions[:2] == [1, 1] and set(versions[2:]) == {2}  # the first tick acted before the swap
    with pytest.raises(ValueError, match="no learned policy"):
        ActorCore(_pool(1), ExpertPolicy(), Outbox("b")).load_weights(newer, 3)
