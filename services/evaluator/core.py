"""EvaluatorCore: one Weights message -> held-out test episodes -> EvalReport, a results row, an MCAP file."""

from __future__ import annotations

import csv
import io
import json
import logging
import os
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from common.errors import InstructioNetError
from common.policy.act import LearnedPolicy
from common.policy.network import InstructioNet
from common.policy.weights import load_into, policy_config, to_model
from common.render.protocol import SceneRenderer
from common.rollout.episode import Step
from common.telemetry.mcap_writer import EpisodeLogWriter, remove_abandoned
from common.train.config import TrainConfig
from common.train.evaluate import evaluate, table
from common.wire.messages import EvalReport, Weights

log = logging.getLogger(__name__)

RESULT_FIELDS = (
    "policy_version",
    "learner_run_id",
    "dataset",
    "episodes",
    "f1b",
    "f1e",
    "f1a",
    "aed",
    "seconds",
    "unix_time",
)
"""The columns of results.csv, one row per evaluation."""


class EvaluationCancelled(Exception):
    """The evaluation was stopped between episodes (the service is closing); nothing was written."""


class ResultsError(InstructioNetError):
    """results.csv exists but is not this evaluator's table (another header)."""


def mcap_name(version: int) -> str:
    """The MCAP file of one evaluation: eval-v<version, 6 digits>.mcap."""
    return f"eval-v{version:06d}.mcap"


class ResultsTable:
    """DIR/results.csv: appended one row per evaluation, header written once, earlier rows never rewritten.

    The file appears with its first row (header and row in one write), so a reader that waits for it
    finds a result. A row torn by a crash (a last line without its newline) was never a whole row; it
    is cut at open.
    """

    HEADER = ",".join(RESULT_FIELDS)

    def __init__(self, path: Path) -> None:
        self.path = path
        self.last_version: int | None = None
        """The policy version of the last row (None for no row)."""
        if not path.exists() or path.stat().st_size == 0:
            return
        data = path.read_bytes()
        if not data.endswith(b"\n"):
            cut = data.rfind(b"\n") + 1
            log.warning("%s: cutting a torn last row (%d bytes)", path, len(data) - cut)
            with open(path, "r+b") as handle:
                handle.truncate(cut)
            data = data[:cut]
        lines = data.decode("utf-8", errors="replace").splitlines()
        if not lines or lines[0] != self.HEADER:
            raise ResultsError(f"{path}: not an evaluator results table (its header is not {self.HEADER!r})")
        rows = list(csv.DictReader(lines))
        if rows:
            try:
                self.last_version = int(rows[-1]["policy_version"])
            except (TypeError, ValueError):
                raise ResultsError(f"{path}: its last row has no policy version: {lines[-1]!r}") from None

    def append(self, report: EvalReport, seconds: float, unix_time: float) -> None:
        """Append one row (after the header, for the first), in one write, flushed to disk."""
        values = {name: getattr(report, name) for name in RESULT_FIELDS[:8]}
        values.update(seconds=round(seconds, 3), unix_time=round(unix_time, 3))
        text = io.StringIO()
        if not self.path.exists() or self.path.stat().st_size == 0:
            text.write(self.HEADER + "\n")
        csv.writer(text, lineterminator="\n").writerow([values[name] for name in RESULT_FIELDS])
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a", encoding="utf-8") as handle:
            handle.write(text.getvalue())
            handle.flush()
            os.fsync(handle.fileno())
        self.last_version = report.policy_version


class EvaluatorCore:
    """Evaluates policy versions: the policy alone on test scenes 0..episodes-1 of the run's dataset.

    Each `evaluate(weights)` builds (or reloads) the model from the message, runs the episodes with
    `common.train.evaluate` (the expert labelling every state for the log, unless `labels` is off),
    appends a row to `folder/results.csv`, writes every episode to `folder/mcap/eval-v<version>.mcap`
    (the format of `instructionet eval --mcap`; written under a temporary name and renamed, so a
    half-written file never has the final name; a restart removes what a killed one left) and
    returns the paper's metric means as an EvalReport. No bus, no metrics: the service wraps it.

    Args:
        config: the training preset (dataset, env options) the policy is evaluated on.
        folder: where results.csv and mcap/ go; a restart appends to the same table.
        episodes: test episodes per evaluation.
        sample: sample every head instead of taking its argmax.
        labels: the expert labels every state for the log (the policy still acts alone).
        device: where inference runs.
        renderer: the env's renderer (None: the EGL renderer; tests pass a fake).
        preset: the preset's name, for the MCAP metadata.
        run: the bus run's name, for the MCAP metadata.
    """

    def __init__(
        self,
        config: TrainConfig,
        folder: str | Path,
        *,
        episodes: int,
        sample: bool = False,
        labels: bool = True,
        device: str | torch.device = "cpu",
        renderer: SceneRenderer | None = None,
        preset: str | None = None,
        run: str | None = None,
    ) -> None:
        if episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {episodes}")
        self.config = config
        self.folder = Path(folder)
        self.episodes = episodes
        self.sample = sample
        self.labels = labels
        self.device = torch.device(device)
        self.renderer = renderer
        self.preset = preset
        self.run = run
        self.run_id = uuid.uuid4().hex[:12]
        """Unique per core (per evaluator process start)."""
        self.results = ResultsTable(self.folder / "results.csv")
        for path in remove_abandoned(self.folder / "mcap"):  # an evaluation a kill -9 cut short
            log.warning("removed %s, the partial log of an evaluator that was killed", path)
        self._model: InstructioNet | None = None

    @property
    def dataset(self) -> str:
        """The report's dataset: name and split."""
        return f"{self.config.dataset}/test"

    @property
    def last_version(self) -> int | None:
        """The policy version of results.csv's last row (None: no evaluation yet)."""
        return self.results.last_version

    def mcap_path(self, version: int) -> Path:
        """Where the evaluation of `version` is logged."""
        return self.folder / "mcap" / mcap_name(version)

    def _load(self, weights: Weights) -> InstructioNet:
        """The model with these weights: the previous one reloaded when the architecture is the same.

        Raises:
            WireError: ("bad_field") a config or tensors that build no model.
        """
        if self._model is not None and self._model.config == policy_config(weights):
            load_into(self._model, weights)
        else:
            self._model = to_model(weights, self.device)
        return self._model

    def evaluate(self, weights: Weights, stop: Callable[[], bool] | None = None) -> EvalReport:
        """Evaluate one policy version; `stop()` is asked after each episode.

        Raises:
            WireError: ("bad_field") weights that build no model (nothing is written).
            EvaluationCancelled: `stop()` said so; nothing is written.
        """
        started = time.monotonic()
        version = weights.policy_version
        policy = LearnedPolicy(self._load(weights), self.device, sample=self.sample, version=version)
        metadata = {
            "run_id": f"{self.run_id}-v{version:06d}",
            "evaluator_run_id": self.run_id,
            "run": self.run,
            "policy_version": version,
            "learner_run_id": weights.learner_run_id,
            "seed": 0,  # common.train.evaluate resets test episode i with seed i, on scene i
            "dataset": self.config.dataset,
            "split": "test",
            "sample": self.sample,
            "labels": self.labels,
            "preset": self.preset,
            "config": self.config.as_dict(),
            "policy_config": json.loads(weights.config),
            "env": self.config.env,
        }
        with EpisodeLogWriter(self.mcap_path(version), metadata) as writer:

            def logged(index: int, steps: list[Step], final: dict[str, Any]) -> None:
                writer.write_episode(
                    steps,
                    final_observation=final,
                    episode_index=index,
                    seed=index,
                    scene_index=index,
                    dataset=self.config.dataset,
                    env_options=self.config.env,
                )
                if stop is not None and stop():
                    raise EvaluationCancelled(f"stopped after {index + 1} of {self.episodes} episodes")

            results = evaluate(
                policy,
                dataset=self.config.dataset,
                episodes=self.episodes,
                env_options=self.config.env,
                renderer=self.renderer,
                on_episode=logged,
                label=self.labels,
            )
        row = table(results)
        report = EvalReport(
            learner_run_id=weights.learner_run_id,
            policy_version=version,
            dataset=self.dataset,
            episodes=len(results),
            f1b=row["f1b"],
            f1e=row["f1e"],
            f1a=row["f1a"],
            aed=row["aed"],
        )
        self.results.append(report, time.monotonic() - started, time.time())
        return report
