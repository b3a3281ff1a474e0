"""Wire codec speed: a 64-transition batch of rendered RC-4 steps and a policy's weights, both ways."""

from __future__ import annotations

import statistics
from collections.abc import Callable, Sequence

import numpy as np

from bench.common import parse_args, pin_cores, report, time_repeats
from bench.scenes import rendered_steps
from common.policy.batch import collate
from common.policy.config import preset
from common.policy.network import InstructioNet
from common.train.transitions import batch_from_steps
from common.wire import codec
from common.wire.messages import Signed, TransitionBatch, Weights
from common.wire.signing import Keyring, Signer

BATCH = 64
MB = 1e6


def rate(fn: Callable[[], object], units: float, repeats: int) -> float:
    """Median units per second of fn()."""
    return units / statistics.median(time_repeats(lambda _: fn(), repeats))


def signing_ms(body: bytes, repeats: int) -> tuple[float, float]:
    """Median ms to sign `body` (one encoded message) into its envelope, and to check that envelope."""
    signer = Signer.generate("actor0")
    trusted = Keyring({signer.name: signer.key.public_key()})
    sealed = signer.sign(body)

    def check() -> None:
        trusted.verify(codec.decode(sealed, Signed, max_bytes=len(sealed)))

    sign = statistics.median(time_repeats(lambda _: signer.sign(body), repeats))
    verify = statistics.median(time_repeats(lambda _: check(), repeats))
    return 1000 * sign, 1000 * verify


def main(argv: Sequence[str] | None = None) -> None:
    """Measure and print the figures, then the JSON line."""
    args = parse_args(__doc__ or "", argv)
    print(pin_cores(args.cores))
    repeats = 20 if args.quick else 200
    batch = batch_from_steps("bench", 0, rendered_steps(BATCH))
    data = codec.encode(batch)
    raw = BATCH * 2 * int(np.prod(batch.transitions[0].image_shape))
    print(f"{BATCH} transitions: {len(data) / 1024:.0f} KiB on the wire ({raw / 1024:.0f} KiB of raw images)")
    decoded = codec.decode(data, TransitionBatch)
    tiny = preset("tiny", num_colors=64, num_shapes=256)  # heads wide enough for any RC-4 label

    def to_tensors() -> object:
        return collate(decoded.transitions, decoded.instructions, tiny)

    model = InstructioNet(preset("small"))
    weights = Weights("bench", 1, "small", {k: v.numpy() for k, v in model.state_dict().items()})
    weights_data = codec.encode(weights)
    print(f"weights (small preset): {len(weights_data) / MB:.1f} MB")
    figures = {
        "batch_bytes": float(len(data)),
        "batch_encode_mb_per_s": rate(lambda: codec.encode(batch), len(data) / MB, repeats),
        "batch_decode_mb_per_s": rate(lambda: codec.decode(data, TransitionBatch), len(data) / MB, repeats),
        # Wire transitions to the training batch's tensors (was: to (observation, label) pairs, which
        # collate then stacked; the old name is kept for that same step).
        "batch_to_pairs_transitions_per_s": rate(to_tensors, BATCH, repeats),
        "weights_encode_mb_per_s": rate(
            lambda: codec.encode(weights), len(weights_data) / MB, max(5, repeats // 10)
        ),
        "weights_decode_mb_per_s": rate(
            lambda: codec.decode(weights_data, Weights), len(weights_data) / MB, max(5, repeats // 10)
        ),
    }
    # Ed25519 over the blake2b-256 digest (common/wire/signing.py): a batch, and the small preset's weights.
    figures["sign_ms_per_batch"], figures["verify_ms_per_batch"] = signing_ms(data, repeats)
    few = max(5, repeats // 10)
    figures["sign_ms_per_weights"], figures["verify_ms_per_weights"] = signing_ms(weights_data, few)
    for name, value in figures.items():
        print(f"{name}: {value:,.3f}")
    units = {name: "MB/s" for name in figures if name.endswith("_mb_per_s")}
    units |= {name: "ms" for name in figures if "_ms_per_" in name}
    units |= {"batch_bytes": "B", "batch_to_pairs_transitions_per_s": "transitions/s"}
    report("codec", figures, units)


if __name__ == "__main__":
    main()
