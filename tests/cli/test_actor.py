"""`instructionet actor`: its flags reach the actor, and bad values are an error line before anything runs."""

from __future__ import annotations

import pytest

from cli import main
from services.actor import main as actor_main
from services.actor.config import ActorConfig
from services.actor.outbox import MAX_PENDING
from tests.helpers import fails

BUS = ["actor", "--connect", "tcp/127.0.0.1:1"]


def test_the_flags_reach_the_actor(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[ActorConfig] = []
    monkeypatch.setattr(actor_main, "run", seen.append)
    assert main([*BUS, "--run", "r1", "--envs", "3", "--alpha", "0.5", "--max-pending", "2"]) == 0
    (config,) = seen
    assert (config.bus.run, config.envs, config.alpha, config.max_pending) == ("r1", 3, 0.5, 2)
    assert config.bus.connect == ("tcp/127.0.0.1:1",) and config.mixture == "step"
    seen.clear()
    assert main([*BUS, "--mixture", "episode"]) == 0
    (config,) = seen
    assert config.max_pending == MAX_PENDING and config.mixture == "episode"
    assert config.alpha is None and config.envs is None and config.seed is None  # the preset's; a random one
    assert config == ActorConfig(bus=config.bus, mixture="episode")  # the defaults are the config's


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        ([*BUS, "--alpha", "1.5"], "--alpha must be in [0, 1], got 1.5"),
        ([*BUS, "--envs", "0"], "--envs: must be an integer in 1..1024, got 0"),
        ([*BUS, "--max-pending", "0"], "--max-pending: must be an integer in 1..4096, got 0"),
        ([*BUS, "--mixture", "sometimes"], "invalid choice: 'sometimes'"),
        ([*BUS, "--preset", "nope"], "nope"),
        ([*BUS, "--name", "a/b"], "--name: actor name 'a/b' may not contain '/'"),
        ([*BUS, "--status-every", "0"], "--status-every must be > 0"),
        ([*BUS, "--replay-shards", "65"], "--replay-shards: must be an integer in 1..64, got 65"),
    ],
)
def test_bad_input_is_a_clear_error(
    args: list[str], expected: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(actor_main, "run", lambda config: pytest.fail("the actor ran"))
    fails(args, capsys, expected)
