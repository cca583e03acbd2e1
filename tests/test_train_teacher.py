"""The train-teacher stage: deterministic ids and payloads, reuse, exact resume after a crash."""

from __future__ import annotations

import pytest

from eaa_cli.errors import ConfigError, UnknownNameError
from eaa_cli.events import open_log
from eaa_cli.stages.train_teacher import TrainTeacherConfig, train_teacher
from eaa_cli.store import ArtifactStore

CONFIG = TrainTeacherConfig(
    env="usar-4room-norubble", episodes=40, eval_every=10, eval_episodes=4, seed=11
)


def hashes(manifest) -> dict[str, str]:
    return {path: out["sha256"] for path, out in manifest.outputs.items()}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    store = ArtifactStore(tmp_path_factory.mktemp("a"))
    return store, train_teacher(CONFIG, store)


def test_same_seed_same_id_and_bytes(uninterrupted, tmp_path) -> None:
    _, first = uninterrupted
    second = train_teacher(CONFIG, ArtifactStore(tmp_path))
    assert second.id == first.id
    assert hashes(second) == hashes(first)  # weights, curve and event log byte-identical


def test_other_seed_other_id(uninterrupted, tmp_path) -> None:
    _, first = uninterrupted
    other = train_teacher(
        TrainTeacherConfig(
            env="usar-4room-norubble", episodes=40, eval_every=10, eval_episodes=4, seed=12
        ),
        ArtifactStore(tmp_path),
    )
    assert other.id != first.id
    assert hashes(other)["policy.pt"] != hashes(first)["policy.pt"]


def test_event_log_matches_history(uninterrupted) -> None:
    store, manifest = uninterrupted
    log = open_log(store.file(manifest, "events.mcap"))
    assert log.complete
    assert log.counts == {"/episode": 40, "/eval": 5}
    episodes = [e for t, e in log.iter(topics="/episode")]
    assert [e["episode"] for e in episodes] == list(range(40))
    assert sum(e["length"] for e in episodes) == manifest.metrics["env_steps"]
    assert episodes[0]["epsilon"] == pytest.approx(0.5 - 0.00064)


def test_resume_after_interrupt_gives_identical_artefact(uninterrupted, tmp_path) -> None:
    _, reference = uninterrupted
    store = ArtifactStore(tmp_path)

    def crash_at_25(progress) -> None:
        if progress.episode == 25:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_teacher(CONFIG, store, checkpoint_every=10, progress=crash_at_25)
    assert store.list() == []  # nothing half-written
    assert (tmp_path / ".scratch" / reference.id / "checkpoint.pt").exists()
    seen: list[int] = []
    resumed = train_teacher(
        CONFIG, store, resume=True, checkpoint_every=10, progress=lambda p: seen.append(p.episode)
    )
    assert seen[0] == 21  # continued after the episode-20 checkpoint
    assert resumed.id == reference.id
    assert hashes(resumed) == hashes(reference)
    assert not (tmp_path / ".scratch" / reference.id).exists()


def test_config_errors() -> None:
    with pytest.raises(ConfigError, match=r"^'episodes' must be an int >= 1; got 0\.$"):
        TrainTeacherConfig(episodes=0)
    with pytest.raises(UnknownNameError, match="Did you mean 'usar-14room'"):
        TrainTeacherConfig(env="usar-14rooms")
