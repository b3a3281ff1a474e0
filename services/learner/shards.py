"""Sampling across replay shards: the learner's batch split over the shards, their answers merged."""

from __future__ import annotations

from collections.abc import Sequence

from common.wire.messages import InstructionImage, SampleBatch


def split(count: int, shards: int, offset: int = 0) -> list[int]:
    """Transitions to ask each shard for: `count` spread as evenly as it goes.

    The `count % shards` shards that take one more start at `offset % shards` (the learner passes its
    round), so over rounds no shard is asked more than another. A shard given 0 is not asked.

    Raises:
        ValueError: count < 1 or shards < 1.
    """
    if count < 1 or shards < 1:
        raise ValueError(f"a split needs count >= 1 and shards >= 1, got {count} over {shards}")
    base, extra = divmod(count, shards)
    return [base + ((shard - offset) % shards < extra) for shard in range(shards)]


def merge(answers: Sequence[SampleBatch], inserted_total: int) -> SampleBatch:
    """One SampleBatch of the shards' answers: their transitions in order, each instruction image once.

    Two shards hold an instruction image under the same (episode, digest) only if it is the same
    image (the digest is of its raw pixels), so either copy serves. `replay_size` is the answers' sum;
    `inserted_total` is given: the run's, the sum of every shard's last total (a shard that did not
    answer this round still counts, so the learning rate's schedule never steps back).

    Raises:
        ValueError: no answers.
    """
    if not answers:
        raise ValueError("nothing to merge: no shard answered")
    images: dict[tuple[int, bytes], InstructionImage] = {}
    for answer in answers:
        for image in answer.instructions:
            images.setdefault((image.episode_id, image.digest), image)
    return SampleBatch(
        tuple(t for answer in answers for t in answer.transitions),
        tuple(images.values()),
        sum(answer.replay_size for answer in answers),
        inserted_total,
    )


class Rests:
    """Which shards a round asks: one that gave nothing rests, twice as long each time in a row.

    A shard that is away, or below its minimum size, answers a sample query only when the replay's
    wait runs out (seconds). Asked every round, it would hold every step that long; resting, it is
    asked again after `first`, `2 * first`, ... up to `longest` seconds, and on that trial the learner
    waits for it only as long as for a shard in good standing (`LearnerService`'s grace) if another
    shard has answered. Pure: the caller passes the clock.
    """

    def __init__(self, shards: int, first: float, longest: float) -> None:
        self.shards = shards
        self.first, self.longest = first, longest
        self._failed = [0] * shards
        self._until = [0.0] * shards

    def asked(self, now: float) -> list[int]:
        """The shards to ask at `now`: those not resting, or every one if all of them are."""
        found = [shard for shard in range(self.shards) if self._until[shard] <= now]
        return found or list(range(self.shards))

    def on_trial(self, shard: int) -> bool:
        """Whether the shard gave nothing the last time it was asked."""
        return self._failed[shard] > 0

    def answered(self, shard: int, ok: bool, now: float) -> None:
        """Record a round's outcome for the shard: an answer clears its rest, none doubles it."""
        if ok:
            self._failed[shard], self._until[shard] = 0, 0.0
            return
        self._failed[shard] += 1
        rest = min(self.longest, self.first * 2 ** (self._failed[shard] - 1))
        self._until[shard] = now + rest
