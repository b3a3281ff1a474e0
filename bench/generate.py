"""RC-k generation speed: scenes per second on one core, for RC-8, RC-4 and RC-2."""

from __future__ import annotations

from collections.abc import Sequence

from bench.common import median_rate, parse_args, pin_cores, report
from common.data.registry import generate_scene, generator_for

DATASETS = ("rc-8", "rc-4", "rc-2")


def measure(name: str, scenes: int, repeats: int) -> float:
    """Median scenes/s generating `scenes` train scenes per repeat (different scenes in every repeat)."""
    gen = generator_for(name)
    generate_scene(gen, 0, "train", 10**6)  # warm-up: catalog build and per-shape collision caches

    def run(repeat: int) -> None:
        for index in range(repeat * scenes, (repeat + 1) * scenes):
            generate_scene(gen, 0, "train", index)

    return median_rate(run, scenes, repeats)


def main(argv: Sequence[str] | None = None) -> None:
    """Run the benchmark and print its figures."""
    args = parse_args(__doc__ or "", argv)
    print(f"generate: {pin_cores(args.cores)}")
    repeats, scenes = (3, 10) if args.quick else (5, 40)
    print(f"generate: median over {repeats} repeats of {scenes} scenes each, one process (sample_rc_scene)")
    figures, units = {}, {}
    for name in DATASETS:
        rate = measure(name, scenes, repeats)
        key = f"{name.replace('-', '')}_scenes_per_s"
        figures[key], units[key] = round(rate, 1), "scenes/s"
        print(f"  {name}: {rate:.1f} scenes/s")
    report("generate", figures, units)


if __name__ == "__main__":
    main()
