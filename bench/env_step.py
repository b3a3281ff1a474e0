"""Env steps per second on RC-8: a scripted run of valid scene-changing actions, and random actions."""

from __future__ import annotations

import statistics
import time
from collections.abc import Generator, Sequence
from typing import Any

import numpy as np

from bench.common import parse_args, pin_cores, report
from common.bricks.catalog import shape_by_name
from common.env.break_and_make import BreakAndMakeEnv
from common.env.cursor import click_button, snap_pixels
from common.env.spaces import Mode, blank_action, translation_index


def _removal(env: BreakAndMakeEnv, obs: dict[str, Any]) -> dict[str, Any] | None:
    """A valid disassemble action for the highest-id brick that has a free, visible snap."""
    scene = env.scene
    for inst in sorted(scene.instances(), key=lambda i: -i.id):
        for snap in inst.shape.snaps:
            if scene.collision.slide_hit(inst.shape, inst.pose, snap.index, ignore=inst.id) is not None:
                continue
            key = "pos_snaps" if click_button(snap.polarity) else "neg_snaps"
            pixels = snap_pixels(obs[key], inst.id, snap.index)
            if len(pixels):
                return blank_action(Mode.DISASSEMBLE, button=click_button(snap.polarity), click=pixels[0])
    return None


def _visible(obs: dict[str, Any], instance: int, stud: bool) -> np.ndarray | None:
    snap_map = obs["pos_snaps" if stud else "neg_snaps"]
    drawn = snap_map[..., 1][snap_map[..., 0] == instance]
    return None if not len(drawn) else snap_pixels(snap_map, instance, int(drawn.min()))[0]


def scripted_actions(
    env: BreakAndMakeEnv, obs: dict[str, Any]
) -> Generator[dict[str, Any], dict[str, Any], None]:
    """Break the model brick by brick (with pushes), switch phase, then cycle through make actions.

    The make cycle inserts a plate, assembles it onto a base plate, lifts and lowers it, and removes
    it again: every action changes the scene or the stack, so each step pays for a re-render.
    """
    while True:
        action = _removal(env, obs)
        if action is None:
            break
        obs = yield action
        obs = yield blank_action(Mode.PUSH)
    obs = yield blank_action(Mode.PHASE)
    plate = shape_by_name("plate_2x4").class_id
    up, down = translation_index(1, 24.0), translation_index(1, -24.0)
    obs = yield blank_action(Mode.INSERT, shape=plate, color=0)  # the base, at the origin
    while True:
        obs = yield blank_action(Mode.INSERT, shape=plate, color=1)
        click, release = _visible(obs, 2, stud=False), _visible(obs, 1, stud=True)
        obs = yield blank_action(Mode.ASSEMBLE, button=0, click=click, release=release)
        for move in (up, down):
            obs = yield blank_action(
                Mode.TRANSLATE, button=0, click=_visible(obs, 2, stud=False), translation=move
            )
        obs = yield blank_action(Mode.DISASSEMBLE, button=0, click=_visible(obs, 2, stud=False))


def run_scripted(env: BreakAndMakeEnv, steps: int, seed: int) -> tuple[float, float]:
    """(steps/s over step() calls only, share of actions that succeeded)."""
    obs, _ = env.reset(seed=seed)
    script = scripted_actions(env, obs)
    action = next(script)
    elapsed, ok = 0.0, 0
    for _ in range(steps):
        start = time.perf_counter()
        obs, _, terminated, truncated, info = env.step(action)
        elapsed += time.perf_counter() - start
        ok += info["ok"]
        if terminated or truncated:
            obs, _ = env.reset()
            script = scripted_actions(env, obs)
            action = next(script)
        else:
            action = script.send(obs)
    return steps / elapsed, ok / steps


def run_random(env: BreakAndMakeEnv, steps: int, seed: int) -> float:
    """Steps/s over step() calls with uniformly random actions."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(steps)]
    elapsed = 0.0
    for action in actions:
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        elapsed += time.perf_counter() - start
        if terminated or truncated:
            env.reset()
    return steps / elapsed


def main(argv: Sequence[str] | None = None) -> None:
    """Run the benchmark and print its figures."""
    args = parse_args(__doc__ or "", argv)
    print(f"env_step: {pin_cores(args.cores)}")
    repeats, steps = (3, 100) if args.quick else (5, 400)
    env = BreakAndMakeEnv(dataset="rc-8", snap_maps=True, max_steps_without_instruction=None)
    env.reset(seed=0)  # warm-up: shader compile, catalog and collision caches
    print(f"env_step: RC-8, median over {repeats} repeats of {steps} steps, one process, 128x128")
    valid = [run_scripted(env, steps, seed) for seed in range(repeats)]
    random = [run_random(env, steps, seed) for seed in range(repeats)]
    valid_rate = statistics.median(v[0] for v in valid)
    valid_share = statistics.median(v[1] for v in valid)
    random_rate = statistics.median(random)
    print(f"  scripted valid actions: {valid_rate:.0f} steps/s ({valid_share:.0%} of actions succeeded)")
    print(f"  random actions:         {random_rate:.0f} steps/s")
    env.close()
    report(
        "env_step",
        {
            "rc8_valid_steps_per_s": round(valid_rate, 1),
            "rc8_random_steps_per_s": round(random_rate, 1),
            "rc8_valid_action_share": round(valid_share, 3),
        },
        {
            "rc8_valid_steps_per_s": "steps/s",
            "rc8_random_steps_per_s": "steps/s",
            "rc8_valid_action_share": "fraction",
        },
    )


if __name__ == "__main__":
    main()
