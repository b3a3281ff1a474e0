"""The episode strip: target first, at most 16 frames with the first and last kept, a predictable size."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from common.telemetry.mcap_reader import EpisodeLogReader
from common.telemetry.strip import GAP, PAD, episode_strip, frame_indices, strip_size, tile_size


def test_frame_indices_keep_every_frame_up_to_the_limit_then_spread_out() -> None:
    assert frame_indices(5) == [0, 1, 2, 3, 4]
    spread = frame_indices(100)
    assert len(spread) == 16 and spread[0] == 0 and spread[-1] == 99 and spread == sorted(set(spread))
    assert frame_indices(40, max_frames=1) == [0]


def test_small_observations_are_scaled_up_by_a_whole_factor() -> None:
    assert (tile_size(128), tile_size(64), tile_size(48), tile_size(256)) == (128, 128, 144, 256)


def test_the_strip_shows_the_target_then_the_frames(expert_log: Path) -> None:
    episode = EpisodeLogReader(expert_log).read(0)
    frames = len(episode.observations)
    strip = episode_strip(episode)
    assert strip.size == strip_size(min(frames, 16), 128)
    pixels = np.asarray(strip)
    target = pixels[PAD : PAD + 128, PAD : PAD + 128]
    np.testing.assert_array_equal(target, episode.observations[0])  # the assembly to rebuild
    last = PAD + min(frames, 16) * (128 + PAD) + GAP
    np.testing.assert_array_equal(pixels[PAD : PAD + 128, last : last + 128], episode.observations[-1])
    first = pixels[PAD : PAD + 128, PAD + 128 + PAD + GAP :][:, :128]  # step 0: a disassemble
    assert (first == (255, 0, 0)).all(axis=-1).any()  # its click is circled in red


def test_an_episode_read_without_images_cannot_be_drawn(expert_log: Path) -> None:
    with pytest.raises(ValueError, match="no frames"):
        episode_strip(EpisodeLogReader(expert_log).read(0, images=False))
