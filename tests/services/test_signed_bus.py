"""Signed services on one bus: forged batches, acks and weights are refused, the real ones keep flowing."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from common.env.break_and_make import BreakAndMakeEnv
from common.policy.config import preset
from common.policy.network import InstructioNet
from common.policy.weights import MAX_VERSION_AHEAD, WEIGHTS_MAX_BYTES, to_weights
from common.rollout.pool import EnvPool
from common.wire import topics
from common.wire.codec import encode
from common.wire.inprocess import InProcessBus, InProcessNetwork
from common.wire.messages import Ack
from common.wire.signing import UNAUTHENTICATED, Credentials, Keyring, Signer, make_keys
from services.actor.core import ActorCore
from services.actor.outbox import Outbox
from services.actor.service import ActorService
from services.replay.core import ReplayCore
from services.replay.service import ReplayService
from tests.fakes import FakeRenderer

RUN = "test"


@pytest.fixture
def keys(tmp_path: Path) -> dict[str, Credentials]:
    paths = make_keys(tmp_path / "keys", ["replay", "learner", "actor0", "actor1"])
    trusted = Keyring.load(tmp_path / "keys" / "trusted.json")
    return {name: Credentials(Signer.load(path), trusted) for name, path in paths.items()}


def _core(name: str) -> ActorCore:
    pool = EnvPool([BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2") for _ in range(2)], seed=5)
    return ActorCore(pool, Outbox(name, resend_after=0.2, max_backoff=0.2), alpha=0.5, batch_size=4)


def _until(condition: Callable[[], bool], act: Callable[[], object] = lambda: None) -> None:
    deadline = time.monotonic() + 10.0
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        act()
        time.sleep(0.005)


def test_a_batch_forged_under_another_actors_id_is_refused_and_the_real_one_stored(
    tmp_path: Path, keys: dict[str, Credentials]
) -> None:
    network = InProcessNetwork()
    replay = ReplayService(
        InProcessBus(network), RUN, ReplayCore(tmp_path / "r", 1000), credentials=keys["replay"]
    )
    victim = ActorService(
        InProcessBus(network), RUN, _core("actor0-0000beef"), weights_timeout=0.1, credentials=keys["actor0"]
    )
    forger = _core("actor0-0000beef")  # the victim's run id, the same seqs, other content
    forger.pool.seed = 99
    attacker = InProcessBus(network)
    for _ in range(4):  # two envs, batches of 4: two batches
        for batch in forger.tick().batches:
            attacker.publish(topics.transitions(RUN), keys["actor1"].seal(batch))  # a real key, not its id
            attacker.publish(topics.transitions(RUN), encode(batch))  # no signature at all
            attacker.publish(topics.transitions(RUN), Signer.generate("actor0").sign(encode(batch)))
    _until(lambda: sum(replay.rejected.values()) == 6)  # the bus delivers on its own threads
    assert replay.rejected["wrong_signer"] == 2 and replay.rejected["unsigned"] == 2
    assert replay.rejected["bad_signature"] == 2 and replay.acked == 0
    for _ in range(4):  # two batches, signed by the victim's own key
        victim.step()
    _until(lambda: replay.acked >= 2)
    assert replay.core.store.inserted == 8  # the two real batches, none of the forged rows
    victim.close()
    replay.close()


def test_forged_acks_and_weights_are_never_acted_on(tmp_path: Path, keys: dict[str, Credentials]) -> None:
    network = InProcessNetwork()
    actor = ActorService(
        InProcessBus(network), RUN, _core("actor0-0000beef"), weights_timeout=0.1, credentials=keys["actor0"]
    )
    attacker = InProcessBus(network)
    actor.step()
    actor.step()  # one batch of 4 out, no replay: pending
    assert len(actor.core.outbox) == 1
    forged_ack = Ack("actor0-0000beef", 0, 4, False)
    attacker.publish(topics.acks(RUN, "actor0-0000beef"), encode(forged_ack))
    attacker.publish(topics.acks(RUN, "actor0-0000beef"), keys["learner"].seal(forged_ack))
    model = InstructioNet(preset("tiny"))
    zeroed = to_weights(model, "learner-evil", 10**9)
    attacker.publish(topics.weights(RUN), Signer.generate("learner").sign(encode(zeroed, WEIGHTS_MAX_BYTES)))
    _until(lambda: sum(actor.rejected.values()) == 3)
    actor.step()
    assert len(actor.core.outbox) == 1 and actor.core.learned is None
    assert actor.rejected["unsigned"] == 1 and actor.rejected["wrong_signer"] == 1
    assert actor.rejected["bad_signature"] == 1
    # The real learner's weights go through.
    real = keys["learner"].seal(to_weights(model, "learner-1", 3), WEIGHTS_MAX_BYTES)
    attacker.publish(topics.weights(RUN), real)
    _until(lambda: actor.core.learned is not None, actor.step)
    assert actor.core.learned is not None and actor.core.policy_version == 3
    actor.close()


def test_on_the_unauthenticated_bus_a_version_far_ahead_is_refused_and_real_versions_keep_flowing() -> None:
    network = InProcessNetwork()
    actor = ActorService(InProcessBus(network), RUN, _core("actor0-0000beef"), weights_timeout=0.1)
    learner = InProcessBus(network)
    model = InstructioNet(preset("tiny"))

    def publish(version: int) -> None:
        weights = UNAUTHENTICATED.seal(to_weights(model, "l", version), WEIGHTS_MAX_BYTES)
        seen = sum(actor.rejected.values())
        learner.publish(topics.weights(RUN), weights)
        _until(
            lambda: actor.core.policy_version == version or sum(actor.rejected.values()) > seen, actor.step
        )

    publish(15)
    publish(15 + MAX_VERSION_AHEAD + 1)
    assert actor.core.policy_version == 15 and actor.rejected["version_ahead"] == 1
    publish(16)
    assert actor.core.policy_version == 16
    assert np.isfinite(actor.metrics.policy_version._value.get())
    actor.close()
