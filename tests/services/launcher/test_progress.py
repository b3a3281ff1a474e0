"""Live progress: scrapes folded into figures and rates; a silent service is only a dash."""

from __future__ import annotations

import socket
import threading

from prometheus_client import CollectorRegistry, Counter, Gauge

from common.telemetry.metrics import serve
from services.launcher.progress import Progress, scrape, total
from tests.helpers import free_port


def test_a_scrape_reads_every_sample_and_an_absent_service_reads_as_nothing() -> None:
    registry = CollectorRegistry()
    Counter("inet_actor_env_steps", "steps", registry=registry).inc(12)
    score = Gauge("inet_evaluator_score", "score", ["metric"], registry=registry)
    score.labels("f1b").set(0.5)
    score.labels("f1a").set(0.25)
    port = free_port()
    serve(registry, port)
    found = scrape(f"http://127.0.0.1:{port}/metrics")
    assert total(found, "inet_actor_env_steps_total") == 12
    assert total(found, "inet_evaluator_score", metric="f1a") == 0.25 and total(found, "nothing") is None
    assert scrape(f"http://127.0.0.1:{free_port()}/metrics") == {}


def _samples(**values: float) -> dict[str, list[tuple[dict[str, str], float]]]:
    return {name: [({}, value)] for name, value in values.items()}


def test_figures_sum_the_actors_and_the_line_shows_rates() -> None:
    progress = Progress()
    scrapes = {
        "actor0": _samples(inet_actor_env_steps_total=100),
        "actor1": _samples(inet_actor_env_steps_total=50),
        "learner": _samples(inet_learner_samples_total=640, inet_learner_policy_version=3),
        "replay": {},
    }
    figures = progress.figures(scrapes)
    assert figures["env_steps"] == 150 and figures["policy_version"] == 3 and "replay_size" not in figures
    first = progress.line(figures, now=10.0)
    assert "env steps 150 |" in first and "replay - held" in first and "policy v3" in first
    scrapes["actor0"] = _samples(inet_actor_env_steps_total=300)
    scrapes["learner"] = _samples(inet_learner_samples_total=1280, inet_learner_policy_version=4)
    second = progress.line(progress.figures(scrapes), now=12.0)
    assert "env steps 350 (100/s)" in second and "(320 samples/s)" in second


def test_the_replay_figures_sum_its_shards() -> None:
    scrapes = {
        "replay0": _samples(inet_replay_size=100, inet_replay_inserts_total=400),
        "replay1": _samples(inet_replay_size=120, inet_replay_inserts_total=500),
        "replay2": {},  # not scraped yet
    }
    figures = Progress().figures(scrapes)
    assert figures["replay_size"] == 220 and figures["inserted"] == 900


def test_the_line_shows_the_loss_and_the_held_out_accuracies_as_they_move() -> None:
    progress = Progress()
    learner = {
        "inet_learner_loss": [({"head": "total"}, 2.5), ({"head": "color"}, 1.79)],
        "inet_learner_heldout_accuracy": [({"head": "mode"}, 0.41), ({"head": "color"}, 0.17)],
    }
    line = progress.line(progress.figures({"learner": learner}), now=1.0)
    assert "loss 2.500" in line and "held-out acc mode 0.41 colour 0.17" in line
    assert "loss - | held-out acc mode - colour -" in progress.line(progress.figures({}), now=2.0)


def test_a_scrape_that_reads_no_http_answer_is_empty() -> None:
    server = socket.create_server(("127.0.0.1", 0))

    def echo() -> None:  # what a TCP self-connect looks like: the request comes back as the answer
        connection, _ = server.accept()
        with connection:
            connection.sendall(connection.recv(4096))

    thread = threading.Thread(target=echo, daemon=True)
    thread.start()
    try:
        assert scrape(f"http://127.0.0.1:{server.getsockname()[1]}/metrics", timeout=5) == {}
    finally:
        thread.join(5)
        server.close()
