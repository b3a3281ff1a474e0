"""The actor core and outbox: numbered batches, kept until acked, resent with backoff; weights swapped."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from common.env.break_and_make import BreakAndMakeEnv
from common.errors import WireError
from common.policy.config import preset
from common.policy.network import InstructioNet
from common.policy.weights import to_weights
from common.rollout.pool import EnvPool
from common.wire.messages import Ack
from common.wire.validate import check_rows
from services.actor.core import ActorCore
from services.actor.outbox import Outbox
from tests.fakes import FakeRenderer


def _pool(k: int = 2) -> EnvPool:
    return EnvPool([BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2") for _ in range(k)], seed=3)


def test_steps_become_numbered_batches_of_the_batch_size() -> None:
    outbox = Outbox("actor-1")
    core = ActorCore(_pool(), outbox, alpha=1.0, batch_size=6)
    sent = [b for _ in range(9) for b in core.tick(now=0.0).batches]  # 18 steps
    assert [b.seq for b in sent] == [0, 1, 2] and all(len(b.transitions) == 6 for b in sent)
    assert all(b.actor_run_id == "actor-1" for b in sent) and len(outbox) == 3 and core.steps == 18


def test_unacknowledged_batches_are_resent_with_backoff_until_acked() -> None:
    outbox = Outbox("actor-1", resend_after=1.0, max_backoff=4.0)
    core = ActorCore(_pool(1), outbox, alpha=1.0, batch_size=2)
    sent = [b for _ in range(4) for b in core.tick(now=0.0).batches]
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
    core = ActorCore(_pool(1), outbox, alpha=1.0, batch_size=1)
    sent = [b for _ in range(5) for b in core.tick(now=0.0).batches]
    assert [b.seq for b in sent] == [0, 1] and core.steps == 2 and outbox.full
    outbox.ack(Ack("actor-1", 0, 1, False))
    assert [b.seq for b in core.tick(now=0.0).batches] == [2]


def test_a_row_the_replay_would_refuse_is_left_out_counted_and_the_rest_sent() -> None:
    core = ActorCore(_pool(1), Outbox("a"), alpha=1.0, batch_size=10**6)
    steps = [core.tick(now=0.0).steps[0] for _ in range(4)]
    label = steps[1].expert
    assert label is not None
    bad = replace(steps[1], expert=replace(label, action={**label.action, "color": 999}))
    outbox = Outbox("b")
    batch = outbox.add([steps[0], bad, *steps[2:]], 0.0)
    assert batch is not None and [t.index for t in batch.transitions] == [steps[i].index for i in (0, 2, 3)]
    check_rows(batch.transitions, batch.instructions)  # what the replay checks: it would take this one
    assert outbox.dropped == {"color": 1} and len(outbox) == 1 and outbox.next_seq == 1
    assert outbox.add([bad], 0.0) is None  # nothing left: nothing numbered, kept or resent
    assert outbox.dropped == {"color": 2} and len(outbox) == 1 and outbox.next_seq == 1


def test_the_expert_acts_until_weights_come_then_newer_ones_are_swapped_in() -> None:
    torch.manual_seed(0)
    model = InstructioNet(preset("tiny"))
    core = ActorCore(_pool(), Outbox("a"), alpha=0.5, batch_size=4)
    core.tick(now=0.0)  # version 0: no weights yet
    assert core.learned is None and core.policy_version == 0
    assert core.load_weights(to_weights(model, "learner-x", 1)) and core.policy_version == 1
    assert core.learned is not None
    learned = core.learned
    for tensor in model.state_dict().values():
        tensor.zero_()
    assert core.load_weights(to_weights(model, "learner-x", 2)) and core.learned is learned  # copied in
    assert all(float(v.abs().sum()) == 0 for v in learned.model.state_dict().values())
    for tensor in model.state_dict().values():
        tensor.fill_(1.0)
    assert not core.load_weights(to_weights(model, "learner-x", 2))  # not newer: ignored
    assert all(float(v.abs().sum()) == 0 for v in learned.model.state_dict().values())
    steps = [b for _ in range(4) for b in core.tick(now=0.0).batches]
    versions = [t.policy_version for b in steps for t in b.transitions]
    assert versions[:2] == [0, 0] and set(versions[2:]) == {2}  # the first tick acted before any weights


def test_the_expert_alone_acts_for_the_warm_up_steps_then_alpha_holds() -> None:
    core = ActorCore(_pool(2), Outbox("a", max_pending=10_000), alpha=0.25, warmup_steps=4)
    core.tick(now=0.0)
    assert core.steps == 2 and core.mixture.alpha == 1.0
    core.tick(now=0.0)
    core.tick(now=0.0)  # steps 4 and 5: past the warm-up
    assert core.steps == 6 and core.mixture.alpha == 0.25


def test_weights_of_another_config_build_a_new_model_and_broken_ones_are_refused() -> None:
    core = ActorCore(_pool(1), Outbox("a"), alpha=0.0)
    core.load_weights(to_weights(InstructioNet(preset("tiny")), "l", 1))
    first = core.learned
    small = InstructioNet(preset("tiny", dense_channels=8))
    assert core.load_weights(to_weights(small, "l2", 2)) and core.learned is not first
    assert core.learned is not None and core.learned.model.config.dense_channels == 8
    broken = to_weights(small, "l2", 3)
    del broken.tensors[next(iter(broken.tensors))]
    with pytest.raises(WireError, match="do not fit"):
        core.load_weights(broken)
    assert core.policy_version == 2
    assert [len(t.steps) for t in (core.tick(), core.tick())] == [1, 1]  # still acting, with version 2


def test_a_per_episode_mixture_restarts_the_coin_of_each_slot_that_ended() -> None:
    core = ActorCore(_pool(4), Outbox("a", max_pending=10_000), alpha=0.5, unit="episode")
    core.load_weights(to_weights(InstructioNet(preset("tiny")), "l", 1))
    for _ in range(40):
        core.tick(now=0.0)
    assert core.episodes > 0 and core.mixture.unit == "episode"


def test_a_core_refuses_a_batch_size_below_one() -> None:
    with pytest.raises(ValueError, match="batch_size"):
        ActorCore(_pool(1), Outbox("a"), alpha=1.0, batch_size=0)
