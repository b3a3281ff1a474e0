"""Attacks on a signed run (every service with its key and the run's trusted keys), from an outsider.

One set of real services for the module: router, replay, learner, evaluator and one actor (`actor0`,
rc2-cpu, 2 envs). The attacker knows the run's name and endpoint, hears everything on the bus, and in
one test holds a stolen key of another actor box (`actor1`): the threat model's "with an actor's key".
"""

from __future__ import annotations

import pytest

from tests.security import attacker as wire
from tests.security.attacker import Attacker, Inbox, Key
from tests.security.harness import Run, wait_for

pytestmark = [pytest.mark.slow, pytest.mark.egl]
RUN = "signed"
SIGNED = True
"""The services of this module sign (conftest.py starts them)."""
VERSION = 1_000_000_000


@pytest.fixture(scope="module")
def heard(attacker: Attacker) -> Inbox:
    """The actor's batches, overheard on the transitions key from here on (the last 16)."""
    return attacker.listen(wire.transitions_key(RUN), keep=16)


@pytest.fixture(scope="module")
def real_batch(heard: Inbox) -> dict:
    """A real batch of the actor (its Signed envelope opened, the signature unchecked)."""
    assert heard.wait(lambda items: bool(items), 30), "no batch heard on the transitions key"
    return wire.unwrap(heard.snapshot()[-1][1])["body"]


def _acked(acks: Inbox, actor_run_id: str) -> list[dict]:
    return wire.acks_heard([item for item in acks.snapshot() if item[0] == wire.acks_key(RUN, actor_run_id)])


def test_b_batches_forged_under_the_real_actors_id_are_refused_and_its_own_stored(
    run: Run, attacker: Attacker, acks: Inbox, heard: Inbox, real_batch: dict
) -> None:
    victim = run.actor_run_id
    assert real_batch["actor_run_id"] == victim
    stolen = Key.load(run.keys / "actor1.key")  # a trusted actor key, but not the one owning `victim`
    sent = max(wire.unwrap(payload)["body"]["seq"] for _, payload in heard.snapshot())
    later = sent + 20  # seqs the actor has not sent yet: a forger there would take their place
    forgeries = {
        "unsigned": lambda body: body,
        "bad_signature": Key.generate("actor0").sign,  # the owner's name, another key
        "wrong_signer": stolen.sign,
    }
    reasons = ["unsigned", "bad_signature", "wrong_signer", "wrong_signer"]
    before = {reason: run.replay.rejected(reason) for reason in set(reasons)}
    conflicts = run.replay.rejected("conflict")
    with run.bounded():
        forged = []
        for i, sign in enumerate([*forgeries.values(), Key.generate("learner").sign]):
            body = wire.batch_body(real_batch, victim, later + i)
            for t in body["transitions"]:
                t["reward"] = 1234.5  # other content than the real batch of that seq will have
            forged.append(later + i)
            attacker.publish(wire.transitions_key(RUN), sign(wire.encode("TransitionBatch", body)))
        wait_for(
            lambda: all(
                run.replay.rejected(reason) >= before[reason] + reasons.count(reason)
                for reason in set(reasons)
            ),
            30,
            "the forged batches refused",
            run,
        )
        reached = max((a["seq"] for a in _acked(acks, victim)), default=-1)
        assert reached < later, f"the actor passed seq {later} before the forgeries arrived: no attack"
        # The real actor reaches those seqs: its batches are stored and acknowledged, not taken as
        # duplicates (nothing of the forger's was stored) and not conflicts.
        wait_for(
            lambda: max((a["seq"] for a in _acked(acks, victim)), default=-1) > forged[-1],
            60,
            "the real seqs",
            run,
        )
    got = _acked(acks, victim)
    for seq in forged:
        first = next(a for a in got if a["seq"] == seq)
        assert first["accepted"] == len(real_batch["transitions"]) and not first["duplicate"], first
    assert run.replay.rejected("conflict") == conflicts


def test_f_loose_envelope_versions_are_refused(run: Run, attacker: Attacker, real_batch: dict) -> None:
    fake = Key.generate("actor0")
    body = wire.encode("TransitionBatch", wire.batch_body(real_batch, wire.fake_run_id("actor0"), 0))
    latest, _ = attacker.query(wire.weights_latest_key(RUN), timeout=10)
    weights = wire.encode("Weights", wire.zeroed(wire.unwrap(latest[0])["body"], 5, "learner-0badf00d"))
    watched = [run.replay, run.actor, run.evaluator]
    before = {s.name: s.rejected("bad_version") for s in watched}
    with run.bounded():
        for version in (True, 1.0):
            attacker.publish(wire.transitions_key(RUN), fake.sign(body, version=version))
            attacker.publish(wire.weights_key(RUN), Key.generate("learner").sign(weights, version=version))
        wait_for(
            lambda: all(s.rejected("bad_version") >= before[s.name] + 2 for s in watched),
            30,
            "bad_version counted by the replay, the actor and the evaluator",
            run,
        )


def test_g_fake_liveliness_tokens_do_not_count_as_actors(run: Run, attacker: Attacker) -> None:
    junk = [f"junk{i}" for i in range(195)] + ["x-0000000g", "x-1234567", "-deadbeef", "x-DEADBEEF", "a-b-c"]
    before = run.learner.rejected("bad_liveliness")
    assert run.learner.value("inet_actors_alive") == 1
    with run.bounded():
        client = Attacker(run.endpoint, RUN)  # its own session: closing it withdraws every token
        try:
            for name in junk:
                client.token(wire.liveliness_key(RUN, "actor", name))
            wait_for(  # the router carries them to every session: the attack is on the bus
                lambda: len(attacker.alive(wire.all_liveliness_key(RUN, "actor"))) >= len(junk) + 1,
                20,
                "the fake tokens on the bus",
                run,
            )
            wait_for(
                lambda: run.learner.rejected("bad_liveliness") >= before + len(junk),
                30,
                "the fake tokens refused",
                run,
            )
            assert run.learner.value("inet_actors_alive") == 1
        finally:
            client.close()
        wait_for(
            lambda: len(attacker.alive(wire.all_liveliness_key(RUN, "actor"))) == 1, 20, "tokens gone", run
        )
    assert run.learner.value("inet_actors_alive") == 1


def test_h_forged_weights_are_refused_by_the_actor_and_the_evaluator(run: Run, attacker: Attacker) -> None:
    latest, _ = attacker.query(wire.weights_latest_key(RUN), timeout=10)
    real = wire.unwrap(latest[0])["body"]
    poison = wire.encode("Weights", wire.zeroed(real, VERSION, "learner-0badf00d"))
    stolen = Key.load(run.keys / "actor1.key")
    reasons = ("unsigned", "bad_signature", "wrong_signer")
    watched = [run.actor, run.evaluator]
    before = {(s.name, r): s.rejected(r) for s in watched for r in reasons}
    acting = run.actor.value("inet_actor_policy_version")
    with run.bounded():
        attacker.publish(wire.weights_key(RUN), poison)
        attacker.publish(wire.weights_key(RUN), Key.generate("learner").sign(poison))
        attacker.publish(wire.weights_key(RUN), stolen.sign(poison))
        wait_for(
            lambda: all(s.rejected(r) >= before[(s.name, r)] + 1 for s in watched for r in reasons),
            30,
            "the forged weights refused",
            run,
        )
        # Real versions keep flowing: the actor takes the learner's next one.
        wait_for(
            lambda: run.actor.value("inet_actor_policy_version") > acting, 60, "a newer real version", run
        )
    assert run.actor.value("inet_actor_policy_version") <= run.learner.value("inet_learner_policy_version")
    assert run.evaluator.value("inet_evaluator_policy_version") < VERSION


def test_e_large_signed_garbage_leaves_the_logs_small(run: Run, attacker: Attacker) -> None:
    big = 6 * 2**20
    payloads = [
        Key("x" * big, Key.generate("actor0").private).sign(b"\x00"),  # a signer name of 6 MB
        wire.encode("Signed", {"signer": "actor0", "signature": b"\x00" * big, "body": b"\x00"}),
        Key.generate("actor0").sign(b"\xc1" * big),  # a signed body of 6 MB that is no message
        wire.encode("Signed", {"signer": "replay", "signature": b"\x00" * 64, "body": b"\xc1" * big}),
    ]
    watched = [run.replay, run.actor]
    before = {s.name: s.rejected_total() for s in watched}
    with run.bounded():
        for payload in payloads:
            attacker.publish(wire.transitions_key(RUN), payload)
            attacker.publish(wire.acks_key(RUN, run.actor_run_id), payload)
        wait_for(
            lambda: all(s.rejected_total() >= before[s.name] + len(payloads) for s in watched),
            30,
            "the garbage refused",
            run,
        )


def test_z_every_batch_the_actor_saw_acknowledged_survives_a_replay_restart(run: Run) -> None:
    acked = run.actor.value("inet_actor_batches_total", result="acked")
    assert run.actor.stop() == 0
    inserted = run.replay.value("inet_replay_inserts_total")
    stored = run.replay.value("inet_replay_batches_total", result="stored")
    assert stored >= acked > 0 and inserted == 8 * stored  # only the actor's batches of 8 went in
    assert run.replay.stop() == 0
    run.replay.restart()
    assert run.replay.restored(timeout=60) == inserted
