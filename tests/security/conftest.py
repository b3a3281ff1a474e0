"""What an attack module shares: its services (its RUN, signed or not), an attacker, the acks."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.security import attacker as wire
from tests.security.attacker import Attacker, Inbox
from tests.security.harness import Run, started, wait_for


@pytest.fixture(scope="module")
def run(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Run]:
    """The module's services (`RUN` names the run, `SIGNED` says whether they sign), once they evaluated."""
    name, signed = request.module.RUN, request.module.SIGNED
    with started(tmp_path_factory.mktemp(name), name, signed=signed) as found:
        wait_for(
            lambda: found.evaluator.value("inet_evaluator_evaluations_total") >= 1, 90, "an evaluation", found
        )
        yield found


@pytest.fixture(scope="module")
def attacker(request: pytest.FixtureRequest, run: Run) -> Iterator[Attacker]:
    client = Attacker(run.endpoint, request.module.RUN)
    yield client
    client.close()


@pytest.fixture(scope="module")
def acks(request: pytest.FixtureRequest, attacker: Attacker) -> Inbox:
    """Every ack the replay sends from here on (to anyone)."""
    return attacker.listen(wire.all_acks_key(request.module.RUN))
