"""`instructionet train` (Algorithm 2 in one process) and `instructionet eval` (the paper's table)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cli.args import at_least

if TYPE_CHECKING:
    from common.rollout.episode import Step


def _positive_minutes(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0 minutes, got {text}")
    return value


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """The `train` and `eval` commands."""
    train = subparsers.add_parser(
        "train",
        help="online imitation learning in one process (paper Algorithm 2)",
        description="Train InstructioNet: epochs of new env steps (alpha mixture, expert labels), then "
        "training samples from the replay. An existing checkpoint in --out is resumed exactly.",
    )
    train.add_argument(
        "--preset", default="rc2-cpu", help="training preset (default rc2-cpu; see docs/train.md)"
    )
    train.add_argument("--out", type=Path, required=True, metavar="RUN", help="run directory")
    train.add_argument(
        "--minutes", type=_positive_minutes, default=None, help="stop after this much wall time"
    )
    train.add_argument("--frames", type=at_least(1), default=None, help="stop at this many env steps")
    train.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    train.add_argument(
        "--compile",
        action="store_true",
        help="compile the training forward with torch.compile (off by default; not measured on a GPU yet)",
    )
    train.add_argument("--seed", type=at_least(0), default=None, help="override the preset's seed")
    train.add_argument("--envs", type=at_least(1), default=None, help="override the number of env copies")
    train.add_argument(
        "--threads",
        type=at_least(1),
        default=None,
        help="torch threads (default: torch's; match the free cores)",
    )
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.set_defaults(func=_train)

    ev = subparsers.add_parser(
        "eval",
        help="run a checkpoint's policy alone on test episodes: F1b, F1e, F1a, AED",
        description="Evaluate a checkpoint on test scenes 0..N-1; print the paper's table as one JSON line.",
    )
    ev.add_argument(
        "--checkpoint",
        type=Path,
        required=True,
        help="a `train` run directory, a learner's --dir, or its checkpoint.pt",
    )
    ev.add_argument("--dataset", default=None, help="dataset (default: the one it was trained on)")
    ev.add_argument(
        "--episodes", type=at_least(1), default=None, help="test episodes (default: the preset's)"
    )
    ev.add_argument(
        "--expert-instructions", action="store_true", help="the expert makes the instruction stack"
    )
    acting = ev.add_mutually_exclusive_group()
    acting.add_argument(
        "--argmax", dest="sample", action="store_false", help="take every head's argmax instead of sampling"
    )
    acting.add_argument(
        "--sample",
        dest="sample",
        action="store_true",
        help="sample every head (the default: the preset's eval_sample, as the paper)",
    )
    ev.set_defaults(sample=None)
    ev.add_argument(
        "--csv", type=Path, default=None, help="per-episode CSV (default: next to the checkpoint)"
    )
    ev.add_argument("--mcap", type=Path, default=None, help="also log every episode to this MCAP file")
    ev.add_argument(
        "--probe",
        type=at_least(1),
        default=None,
        metavar="STATES",
        help="also each head's accuracy on this many expert states of test scenes, with 95%% intervals",
    )
    ev.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    ev.set_defaults(func=_eval)


def _train(args: argparse.Namespace) -> int:
    from common.train.config import train_preset
    from common.train.loop import Trainer

    if args.threads is not None:
        import torch

        torch.set_num_threads(args.threads)
    overrides = {k: v for k, v in (("seed", args.seed), ("envs", args.envs)) if v is not None}
    config = train_preset(args.preset, **overrides)
    trainer = Trainer(config, args.out, device=args.device, preset=args.preset, compile=args.compile)
    try:
        trainer.run(frames=args.frames, minutes=args.minutes, progress=not args.no_progress)
    finally:
        trainer.close()
    c = trainer.counters
    print(
        f"{args.out}: {c['frames']} frames, {c['samples']} samples, {c['epochs']} epochs, "
        f"policy version {trainer.policy.version}; log.jsonl, curve.png, checkpoint.pt"
    )
    return 0


def _eval(args: argparse.Namespace) -> int:
    from common.policy.act import LearnedPolicy
    from common.train.evaluate import endings, evaluate, intervals, table, write_csv
    from common.train.model import load_policy

    model, config, version = load_policy(args.checkpoint, device=args.device)
    sample = config.eval_sample if args.sample is None else args.sample
    policy = LearnedPolicy(model, args.device, sample=sample, version=version)
    dataset = args.dataset or config.dataset
    episodes = args.episodes or config.eval_episodes
    log = None
    if args.mcap is not None:
        from common.telemetry.mcap_writer import EpisodeLogWriter

        metadata = {"policy_version": version, "checkpoint": str(args.checkpoint), "sample": sample}
        log = EpisodeLogWriter(args.mcap, {**metadata, "expert_instructions": args.expert_instructions})

    def logged(index: int, steps: list[Step], final: dict[str, Any]) -> None:
        assert log is not None
        log.write_episode(
            steps,
            final_observation=final,
            episode_index=index,
            seed=index,
            scene_index=index,
            dataset=dataset,
            env_options=config.env,
        )

    try:
        results = evaluate(
            policy,
            dataset=dataset,
            episodes=episodes,
            expert_instructions=args.expert_instructions,
            env_options=config.env,
            on_episode=None if log is None else logged,
        )
    except BaseException:
        if log is not None:
            log.abort()
        raise
    if log is not None:
        log.close()
    folder = args.checkpoint.parent if args.checkpoint.suffix == ".pt" else args.checkpoint
    csv_path = args.csv or folder / f"eval-{dataset}-v{version}.csv"
    write_csv(results, csv_path)
    row = {
        "dataset": dataset,
        "policy_version": version,
        "expert_instructions": args.expert_instructions,
        "sample": sample,
        **table(results),
        **intervals(results),
        **endings(results),
        "csv": str(csv_path),
        **({} if args.mcap is None else {"mcap": str(args.mcap)}),
    }
    if args.probe is not None:
        from dataclasses import replace

        from common.train.probe import HeldOutProbe, head_intervals

        probe = HeldOutProbe(replace(config, dataset=dataset), args.probe)
        row["heldout"] = {
            head: {k: round(v, 4) for k, v in measured.items()}
            for head, measured in head_intervals(probe.measure(model)).items()
        }
    print(json.dumps(row))
    return 0
