"""Attacks on an unauthenticated run (no keys: the default bus), from an outsider.

One set of real services for the module: router, replay, learner, evaluator and one actor (rc2-cpu,
2 envs). Without signatures anyone on the bus is believed as to who they are; what the services must
still refuse is what cannot be trained on, what costs memory, what fills the disk and what would
freeze the run on a forged version.
"""

from __future__ import annotations

import os

import msgpack
import pytest

from tests.security import attacker as wire
from tests.security.attacker import Attacker, Inbox
from tests.security.harness import Run, wait_for

pytestmark = [pytest.mark.slow, pytest.mark.egl]
RUN = "unsigned"
SIGNED = False
"""The services of this module sign (conftest.py starts them)."""
VERSION = 1_000_000_000


@pytest.fixture(scope="module")
def real_batch(attacker: Attacker) -> dict:
    """A real batch of the actor, overheard on the transitions key, with a row that has an instruction."""
    heard = attacker.listen(wire.transitions_key(RUN), keep=16)

    def instructed(items: list[tuple[str, bytes]]) -> list[dict]:
        bodies = [wire.decode(payload)["body"] for _, payload in items]
        return [b for b in bodies if any(t["instruction"] for t in b["transitions"])]

    assert heard.wait(lambda items: bool(instructed(items)), 30), "no batch with an instruction image heard"
    return instructed(heard.snapshot())[-1]


def _acked(acks: Inbox, actor_run_id: str) -> list[dict]:
    return wire.acks_heard([item for item in acks.snapshot() if item[0] == wire.acks_key(RUN, actor_run_id)])


def _send(attacker: Attacker, body: dict) -> None:
    attacker.publish(wire.transitions_key(RUN), wire.encode("TransitionBatch", body))


def test_a_an_image_frame_claiming_a_huge_size_is_refused_and_the_learner_lives(
    run: Run, attacker: Attacker, acks: Inbox, real_batch: dict
) -> None:
    bomb = wire.zstd_claiming(2**40)  # 17 bytes that say "a terabyte"
    assert len(bomb) < 32
    control = wire.batch_body(real_batch, wire.fake_run_id(), 0)
    in_image = wire.batch_body(real_batch, wire.fake_run_id(), 0)
    in_image["transitions"][3]["image"] = bomb
    in_instruction = wire.batch_body(real_batch, wire.fake_run_id(), 0)
    referred = {
        (t["episode_id"], t["instruction"]) for t in in_instruction["transitions"] if t["instruction"]
    }
    assert referred, "the overheard batch refers to no instruction image"
    for image in in_instruction["instructions"]:
        if (image["episode_id"], image["digest"]) in referred:
            image["image"] = bomb
    refused = run.replay.rejected("bad_row") + run.replay.rejected("bad_field")
    steps = run.learner.value("inet_learner_train_steps_total")
    with run.bounded():
        _send(attacker, control)  # the same batch unpoisoned is taken: the refusals below are the bomb's
        for _ in range(3):  # a resend loop, as a crash-looping actor would make
            _send(attacker, in_image)
            _send(attacker, in_instruction)
        wait_for(lambda: _acked(acks, control["actor_run_id"]), 30, "the control batch acknowledged", run)
        wait_for(
            lambda: run.replay.rejected("bad_row") + run.replay.rejected("bad_field") >= refused + 6,
            30,
            "the bombs refused",
            run,
        )
        wait_for(lambda: run.learner.value("inet_learner_train_steps_total") > steps, 60, "a train step", run)
    assert not _acked(acks, in_image["actor_run_id"]) and not _acked(acks, in_instruction["actor_run_id"])


def test_a_an_image_only_decompression_can_refuse_is_skipped_by_the_learner(
    run: Run, attacker: Attacker, acks: Inbox
) -> None:
    # A frame that states exactly 128x128x3 bytes and ends where its one block ends, but whose block is
    # junk: the replay cannot tell (it decompresses nothing) and takes it; the learner must skip the row.
    junk = wire.zstd_claiming(128 * 128 * 3, block=os.urandom(200), kind=2)
    bodies = []
    for _ in range(60):  # enough rows of poison among the real ones that the learner soon draws one
        body = wire.scratch_batch(wire.fake_run_id(), 0, rows=8)
        for t in body["transitions"]:
            t["image"] = junk
        bodies.append(body)
    skipped = run.learner.rejected("bad_row")
    with run.bounded():
        for body in bodies:
            _send(attacker, body)
        wait_for(lambda: _acked(acks, bodies[-1]["actor_run_id"]), 30, "the poison stored", run)
        steps = run.learner.value("inet_learner_train_steps_total")
        wait_for(
            lambda: run.learner.rejected("bad_row") > skipped, 60, "the learner skipping a poisoned row", run
        )
        wait_for(lambda: run.learner.value("inet_learner_train_steps_total") > steps, 60, "a train step", run)


def test_c_a_sample_request_for_300000_is_refused_before_anything_is_drawn(
    run: Run, attacker: Attacker
) -> None:
    before = run.replay.rejected("too_many")
    request = wire.encode("SampleRequest", {"learner_run_id": "mallory-0badf00d", "count": 300_000})
    with run.bounded():
        for _ in range(20):
            ok, errors = attacker.query(wire.sample_key(RUN), request, timeout=10)
            assert not ok and errors, (ok, errors)
        wait_for(lambda: run.replay.rejected("too_many") >= before + 20, 10, "too_many counted", run)


def test_d_batches_labelled_with_an_unknown_mode_are_refused_and_training_goes_on(
    run: Run, attacker: Attacker, acks: Inbox, real_batch: dict
) -> None:
    forged = []
    for _ in range(5):
        body = wire.batch_body(real_batch, wire.fake_run_id(), 0)
        for t in body["transitions"]:
            t["mode"] = 99
        forged.append(body)
    before = run.replay.rejected("bad_row")
    steps = run.learner.value("inet_learner_train_steps_total")
    with run.bounded():
        for body in forged:
            _send(attacker, body)
        wait_for(lambda: run.replay.rejected("bad_row") >= before + len(forged), 30, "bad_row counted", run)
        wait_for(lambda: run.learner.value("inet_learner_train_steps_total") > steps, 60, "a train step", run)
    assert not any(_acked(acks, body["actor_run_id"]) for body in forged)


def test_e_a_few_6_mb_garbage_messages_leave_the_logs_small(
    run: Run, attacker: Attacker, real_batch: dict
) -> None:
    big = 6 * 2**20
    huge = "x" * big
    # (A batch whose actor_run_id is 6 MB kills the replay: test_replay_run_ids.py.)
    batch = wire.batch_body(real_batch, wire.fake_run_id(), 0)
    batch["transitions"][0]["image"] = os.urandom(big)  # a 6 MB image frame that is none
    payloads = [
        os.urandom(big),  # not msgpack
        b"\x83" + os.urandom(big),  # a map header, then junk
        msgpack.packb({"type": huge, "version": 1, "body": {}}),  # unknown type of 6 MB
        msgpack.packb({"type": "TransitionBatch", "version": huge, "body": {}}),  # a version of 6 MB
        msgpack.packb({"type": "Ack", "version": 1, "body": {"actor_run_id": huge}}),  # bad fields
        wire.encode("TransitionBatch", batch),
    ]
    keys = [wire.transitions_key(RUN), wire.weights_key(RUN), wire.acks_key(RUN, run.actor_run_id)]
    watched = [run.replay, run.actor, run.evaluator]
    before = {s.name: s.rejected_total() for s in watched}
    with run.bounded():
        for payload in payloads:
            for key in keys:
                attacker.publish(key, payload)
            attacker.query(wire.sample_key(RUN), payload, timeout=10)
        wait_for(
            lambda: (
                run.replay.rejected_total() >= before["replay"] + 2 * len(payloads)
                and run.actor.rejected_total() >= before["actor"] + 2 * len(payloads)
                and run.evaluator.rejected_total() >= before["evaluator"] + len(payloads)
            ),
            60,
            "the garbage refused",
            run,
        )


def test_f_loose_envelope_versions_are_refused(run: Run, attacker: Attacker, real_batch: dict) -> None:
    batch = wire.batch_body(real_batch, wire.fake_run_id(), 0)
    latest, _ = attacker.query(wire.weights_latest_key(RUN), timeout=10)
    weights = wire.zeroed(wire.decode(latest[0])["body"], 5, "learner-0badf00d")
    request = {"learner_run_id": "mallory-0badf00d", "count": 4}
    watched = [run.replay, run.actor, run.evaluator]
    before = {s.name: s.rejected("bad_version") for s in watched}
    with run.bounded():
        for version in (True, 1.0):
            attacker.publish(wire.transitions_key(RUN), wire.encode("TransitionBatch", batch, version))
            attacker.publish(wire.weights_key(RUN), wire.encode("Weights", weights, version))
            ok, _ = attacker.query(
                wire.sample_key(RUN), wire.encode("SampleRequest", request, version), timeout=10
            )
            assert not ok
        wait_for(
            lambda: (
                run.replay.rejected("bad_version") >= before["replay"] + 4
                and run.actor.rejected("bad_version") >= before["actor"] + 2
                and run.evaluator.rejected("bad_version") >= before["evaluator"] + 2
            ),
            30,
            "bad_version counted",
            run,
        )


def test_h_weights_a_billion_versions_ahead_are_refused_and_real_ones_keep_flowing(
    run: Run, attacker: Attacker
) -> None:
    latest, _ = attacker.query(wire.weights_latest_key(RUN), timeout=10)
    poison = wire.encode("Weights", wire.zeroed(wire.decode(latest[0])["body"], VERSION, "learner-0badf00d"))
    acting = run.actor.value("inet_actor_policy_version")
    assert acting >= 1  # the actor holds real weights
    watched = [run.actor, run.evaluator]
    before = {s.name: s.rejected("version_ahead") for s in watched}
    with run.bounded():
        attacker.publish(wire.weights_key(RUN), poison)
        wait_for(
            lambda: all(s.rejected("version_ahead") >= before[s.name] + 1 for s in watched),
            30,
            "version_ahead counted by the actor and the evaluator",
            run,
        )
        wait_for(
            lambda: run.actor.value("inet_actor_policy_version") > acting, 60, "a newer real version", run
        )
    assert run.actor.value("inet_actor_policy_version") <= run.learner.value("inet_learner_policy_version")
    assert run.evaluator.value("inet_evaluator_policy_version") < VERSION


def test_z_every_acknowledged_batch_survives_a_replay_restart(run: Run, acks: Inbox) -> None:
    acked = run.actor.value("inet_actor_batches_total", result="acked")
    assert run.actor.stop() == 0
    inserted = run.replay.value("inet_replay_inserts_total")
    stored = run.replay.value("inet_replay_batches_total", result="stored")
    heard = wire.acks_heard(acks.snapshot())
    assert stored >= acked > 0
    assert inserted >= sum(a["accepted"] for a in heard if not a["duplicate"])
    assert run.replay.stop() == 0
    run.replay.restart()
    assert run.replay.restored(timeout=60) == inserted
