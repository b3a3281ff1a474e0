"""`instructionet episode ...`: look at an MCAP episode log (summary, picture strip) and replay it."""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cli.args import at_least, image_path

if TYPE_CHECKING:
    from common.telemetry.mcap_reader import RecordedStep

METRICS = ("f1b", "f1e", "f1a", "aed")


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """The `episode` group: `episode show` and `episode replay`."""
    group = subparsers.add_parser("episode", help="inspect and replay MCAP episode logs")
    group.set_defaults(group_parser=group)
    sub = group.add_subparsers(dest="episode_command", metavar="SUBCOMMAND")
    show = sub.add_parser(
        "show",
        help="print a log's episodes, steps, scores and metadata; draw one episode as a PNG strip",
        description="Summarise an episode log; with --out, draw episode K: the target, then its frames.",
    )
    show.add_argument("file", type=Path, metavar="FILE.mcap", help="an episode log")
    show.add_argument(
        "--episode", type=at_least(0), default=None, help="the episode to draw (default: the first)"
    )
    show.add_argument("--out", type=image_path, default=None, help="write the strip to this .png")
    show.add_argument(
        "--frames", type=at_least(1, 64), default=16, help="at most this many frames in the strip (1..64)"
    )
    show.set_defaults(func=_show)
    replay = sub.add_parser(
        "replay",
        help="re-simulate every episode from its seed and actions; check it reaches the same scores",
        description="Replay each logged episode in a fresh env; exit 0 when all reproduce, 1 otherwise.",
    )
    replay.add_argument("file", type=Path, metavar="FILE.mcap", help="an episode log")
    replay.set_defaults(func=_replay)


def _scores(scores: dict[str, float]) -> str:
    return " ".join(f"{name} {scores[name]:.3f}" for name in METRICS)


def _step_line(step: RecordedStep) -> str:
    """One step: its action's mode and the fields that mode reads, the env's code, the expert's kind."""
    from common.env.spaces import MODE_KEYS, Mode

    mode: Any = step.action.get("mode")
    try:
        keys: tuple[str, ...] = MODE_KEYS[Mode(mode)]
    except (TypeError, ValueError):
        keys = tuple(k for k in step.action if k != "mode")
    action = " ".join([step.name, *(f"{k} {_value(step.action.get(k))}" for k in keys)])
    label = step.label["kind"] if step.label is not None else "unlabelled"
    return f"  step {step.index}: {action} -> {step.result['code']}; expert {label}"


def _value(value: Any) -> str:
    return str(tuple(value.tolist())) if isinstance(value, np.ndarray) else repr(value)


def _show(args: argparse.Namespace) -> int:
    from common.errors import EpisodeLogError
    from common.telemetry.mcap_reader import EpisodeLogReader
    from common.telemetry.strip import episode_strip

    log = EpisodeLogReader(args.file)
    episodes = log.episodes
    # Chosen before anything is printed, so a bad --episode is an error, not half a summary.
    chosen = None
    if args.episode is not None:
        chosen = log.entry(args.episode)
    elif args.out is not None:
        if not episodes:
            raise EpisodeLogError(f"{args.file} holds no episode to draw")
        chosen = episodes[0]
    print(f"{args.file}: {len(episodes)} episodes, {sum(e.steps for e in episodes)} steps")
    print(f"metadata: {json.dumps(log.run, sort_keys=True)}")
    for e in episodes:
        print(
            f"episode {e.episode_index}: seed {e.seed}, {e.env['dataset']} {e.env['split']} scene "
            f"{e.scene_index}, {e.steps} steps, {e.ending}; {_scores(e.scores)}"
        )
    if episodes:
        mean = {m: statistics.fmean(e.scores[m] for e in episodes) for m in METRICS}
        print(f"mean of {len(episodes)}: {_scores(mean)}")
    if chosen is None:
        return 0
    episode = log.read(chosen.episode_index, images=args.out is not None)
    if args.episode is not None:
        print(f"episode {chosen.episode_index}:")
        for step in episode.steps:
            print(_step_line(step))
    if args.out is not None:
        strip = episode_strip(episode, max_frames=args.frames)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        strip.save(args.out)
        print(f"{args.out}: episode {chosen.episode_index}, {strip.size[0]}x{strip.size[1]} pixels")
    return 0


def _replay(args: argparse.Namespace) -> int:
    from common.telemetry.mcap_reader import EpisodeLogReader
    from common.telemetry.replay import replay_episodes

    log = EpisodeLogReader(args.file)
    recorded = (log.read(e.episode_index, images=False) for e in log.episodes)
    differ = 0
    for result in replay_episodes(recorded):
        if result.reproduced:
            print(
                f"episode {result.episode_index}: {result.steps} steps, reproduced; {_scores(result.scores)}"
            )
        else:
            differ += 1
            print(f"episode {result.episode_index}: DIFFERS: {result.difference}")
    count = len(log.episodes)
    print(f"{args.file}: {count - differ} of {count} episodes reproduced")
    return 1 if differ else 0
