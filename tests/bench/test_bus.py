"""bench.bus's machinery on the in-process bus: every batch stored once and acknowledged, none resent."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from bench import bus
from common.env.break_and_make import BreakAndMakeEnv
from common.rollout.episode import Step, run_episode
from common.rollout.policy import ExpertPolicy
from common.wire.messages import Ack
from tests.fakes import FakeRenderer


@pytest.fixture(scope="module")
def chunks() -> list[list[Step]]:
    env = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2", split="test")
    steps: list[Step] = []
    seed = 0
    while len(steps) < 2 * bus.BATCH:
        steps += run_episode(env, ExpertPolicy(), seed=seed, index=seed, episode_id=seed)
        seed += 1
    return [steps[: bus.BATCH], steps[bus.BATCH : 2 * bus.BATCH]]


def test_fresh_outboxes_hold_every_batch_again_and_share_the_batches(chunks: list[list[Step]]) -> None:
    numbered = bus.Numbered("a", chunks, 3)
    first, second = numbered.fresh(), numbered.fresh()
    assert [b.seq for b in numbered.batches] == [0, 1, 2]
    assert len(first) == len(second) == 3
    for batch in numbered.batches:
        first.ack(Ack("a", batch.seq, bus.BATCH, False))
    assert len(first) == 0 and len(second) == 3 and len(numbered.outbox) == 3
    assert second.due(bus.RESEND_AFTER)[0] is numbered.batches[0]  # shared, not copied


def test_two_actors_get_every_batch_stored_and_acked(chunks: list[list[Step]]) -> None:
    actors = [bus.Numbered(f"actor-{i}", chunks, 5) for i in range(2)]
    result = bus.run_once(bus.inprocess_sessions(), actors, router_pid=os.getpid())
    assert result.transitions_per_s > 0 and result.mb_per_s > 0 and result.cpu_ms_per_batch > 0
    assert result.resends == 0
    # The numbered batches stay pending in the templates: a second run sends them all again.
    assert bus.run_once(bus.inprocess_sessions(), actors[:1], router_pid=os.getpid()).resends == 0


def test_the_router_takes_the_zenoh_config_file_and_a_bad_one_stops_it(tmp_path: Path) -> None:
    config = tmp_path / "zenoh.json5"
    config.write_text("{transport: {shared_memory: {enabled: false}}}")
    with bus.router(tmp_path / "router.log", config) as (endpoint, pid):
        assert endpoint.startswith("tcp/127.0.0.1:") and pid > 0
    assert "listening" in (tmp_path / "router.log").read_text()
    bad = tmp_path / "bad.json5"
    bad.write_text("{transport: ")
    with pytest.raises(RuntimeError, match="the router exited"), bus.router(tmp_path / "bad.log", bad):
        pass
