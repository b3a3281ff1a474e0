"""docs/wire.md's outside-client example decodes a real TransitionBatch with plain msgpack and numpy."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from common.wire import codec, topics
from common.wire.images import compress_image, instruction_digest
from common.wire.messages import InstructionImage, Transition, TransitionBatch

DOC = Path(__file__).parents[3] / "docs" / "wire.md"


def example() -> str:
    text = DOC.read_text()
    section = text[text.index("## Reading a TransitionBatch from outside") :]
    found = re.search(r"```python\n(.*?)```", section, re.S)
    assert found is not None
    return found.group(1)


def test_the_outside_client_example_reads_a_batch(capsys: pytest.CaptureFixture[str]) -> None:
    target = np.full((4, 4, 3), 7, np.uint8)
    digest = instruction_digest(target)
    mask = np.zeros((4, 4), bool)
    mask[1, 2] = mask[3, 3] = True

    def step(index: int, instruction: bytes) -> Transition:
        return Transition(
            5, index, (4, 4, 3), compress_image(np.full((4, 4, 3), index, np.uint8)), instruction, 0, None,
            4, 0, 0, 0, 0, 1, (1, 2), (0, 0), np.packbits(mask).tobytes(), bytes(2), 17, 0.0,
            False, False, False,
        )  # fmt: skip

    batch = TransitionBatch(
        "actor-x", 3, (step(0, b""), step(1, digest)), (InstructionImage(5, digest, compress_image(target)),)
    )
    exec(example(), {"data": codec.encode(batch)})
    assert capsys.readouterr().out.splitlines() == [
        "actor-x 3 5 0 4 [1, 2] 2 policy 17",
        "actor-x 3 5 1 4 [1, 2] 2 policy 17",
    ]


def test_every_key_function_is_in_the_table() -> None:
    text = DOC.read_text()
    public = [
        n for n in vars(topics) if not n.startswith("_") and callable(getattr(topics, n)) and n != "name"
    ]
    for name in public:
        assert f"`{name}(" in text, name
    for reason in codec.REASONS:
        assert f"| `{reason}` |" in text, reason
