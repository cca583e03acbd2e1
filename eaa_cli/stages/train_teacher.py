"""Stage ``train-teacher``: train a COMA team from scratch and store it as a ``teacher`` artefact.

Reads: nothing but its config. Writes (kind ``teacher``): ``policy.pt``, ``teacher.json``,
``curve.json`` (clean greedy evaluations: training episode -> mean/std return) and ``events.mcap``
(``/episode`` per training episode, ``/eval`` per evaluation).

Training is resumable: every ``checkpoint_every`` episodes the learner state and the history so far
are saved in the store's scratch directory for this artefact id; ``resume=True`` continues from
there. Every episode draws from generators derived from (seed, episode index), so a resumed run
ends with exactly the same artefact as an uninterrupted one.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from eaa_cli.envs import make, spec
from eaa_cli.errors import ConfigError, check_int
from eaa_cli.events import Episode, Eval, EventWriter
from eaa_cli.learners import LEARNERS
from eaa_cli.learners.coma import ComaConfig, ComaLearner, run_episode
from eaa_cli.seeding import child_seed, make_rng, single_threaded
from eaa_cli.stages.teachers import make_learner, write_teacher_files
from eaa_cli.store import ArtifactStore, Build, Manifest

__all__ = ["TrainTeacherConfig", "TrainProgress", "train_teacher"]

logger = logging.getLogger(__name__)

CHECKPOINT_FILE = "checkpoint.pt"


@dataclass(frozen=True, kw_only=True)
class TrainTeacherConfig:
    """Everything that determines a trained teacher (and so its artefact id)."""

    env: str = "usar-4room"
    """registered env id (`eaa envs list`)"""
    env_overrides: dict[str, Any] = field(default_factory=dict)
    """env config fields to override, e.g. {"n_rubble": 2}"""
    learner: str = "coma"
    """learner name; COMA is the paper's learner for USAR"""
    episodes: int = 16000
    """training episodes (paper: 16,000 for the USAR teachers)"""
    seed: int = 0
    """the one seed every random draw derives from"""
    eval_every: int = 200
    """training episodes between clean greedy evaluations"""
    eval_episodes: int = 50
    """episodes per evaluation (original: 50)"""
    coma: ComaConfig = field(default_factory=ComaConfig)
    """COMA hyperparameters (the original code's values)"""

    def __post_init__(self) -> None:
        spec(self.env)  # unknown env id -> UnknownNameError with "did you mean"
        LEARNERS.get(self.learner)
        for name in ("episodes", "eval_every", "eval_episodes"):
            check_int(name, getattr(self, name))
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"'seed' must be an int >= 0; got {self.seed!r}.")

    @property
    def eval_points(self) -> list[int]:
        """Training-episode counts at which the policy is evaluated (0, every k, and the end)."""
        points = list(range(0, self.episodes, self.eval_every))
        return points + [self.episodes]


@dataclass(frozen=True)
class TrainProgress:
    """What the training loop reports after each episode (the CLI's progress bar reads it)."""

    episode: int
    n_episodes: int
    epsilon: float
    recent_return: float
    eval_return: float | None


def _evaluate_at(
    env: Any, learner: ComaLearner, config: TrainTeacherConfig, episode: int
) -> dict[str, Any]:
    """A clean greedy evaluation (no exploration, no update) after ``episode`` training episodes."""
    returns, lengths = [], []
    for k in range(config.eval_episodes):
        batch, ep_return = run_episode(
            env, learner, seed=child_seed(config.seed, "eval", episode, k), rng=None, explore=False
        )
        returns.append(float(ep_return))
        lengths.append(batch.n_steps)
    return {
        "episode": episode,
        "mean_return": float(np.mean(returns)),
        "std_return": float(np.std(returns)),
        "mean_length": float(np.mean(lengths)),
        "returns": returns,
    }


def _write_events(writer: EventWriter, record: dict[str, Any]) -> None:
    if record["type"] == "episode":
        writer.write(
            Episode(
                episode=record["episode"],
                episode_return=record["return"],
                length=record["length"],
                epsilon=record["epsilon"],
                budget_left=None,
                internal_model_size=None,
                terminated=record["terminated"],
                extra=record["stats"],
            ),
            clock=record["clock"],
        )
    else:
        writer.write(
            Eval(
                episode=record["episode"],
                n_episodes=len(record["returns"]),
                mean_return=record["mean_return"],
                std_return=record["std_return"],
                mean_length=record["mean_length"],
                mode="policy",
                returns=record["returns"],
            ),
            clock=record["clock"],
        )
        writer.flush()  # an eval closes a chunk: a killed run keeps everything up to its last eval


def _save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


@single_threaded()
def train_teacher(
    config: TrainTeacherConfig,
    store: ArtifactStore,
    *,
    name: str | None = None,
    force: bool = False,
    resume: bool = False,
    checkpoint_every: int = 500,
    command: list[str] | None = None,
    progress: Callable[[TrainProgress], None] | None = None,
) -> Manifest:
    """Train a teacher with ``config`` and return the manifest of its ``teacher`` artefact.

    A finished artefact with the same id is returned as is unless ``force``. With ``resume`` the run
    continues from the last checkpoint of this id, if there is one.
    """
    started = time.perf_counter()
    with store.build(
        kind="teacher",
        stage="train-teacher",
        config=asdict(config),
        inputs=[],
        seed=config.seed,
        command=command or [],
        force=force,
    ) as build:
        if build.reused:
            logger.info("teacher %s already built; reusing it", build.id)
        else:
            _train(config, build, resume, checkpoint_every, progress)
            build.wall_time_s = time.perf_counter() - started
    manifest = build.manifest
    if name:
        store.set_name(name, manifest.id)
    return manifest


def _train(
    config: TrainTeacherConfig,
    build: Build,
    resume: bool,
    checkpoint_every: int,
    progress: Callable[[TrainProgress], None] | None,
) -> None:
    """The loop: one episode and one update at a time, evaluations, checkpoints, payloads."""
    env = make(config.env, **config.env_overrides)
    eval_env = make(config.env, **config.env_overrides)
    learner = make_learner(env, config.coma, child_seed(config.seed, "learner"))
    checkpoint = build.scratch / CHECKPOINT_FILE

    # --- history so far: one record per training episode and per evaluation, in log order
    history: list[dict[str, Any]] = []
    start, clock = 0, 0
    if checkpoint.exists():
        if resume:
            state = torch.load(checkpoint, weights_only=True, map_location="cpu")
            learner.load_state_dict(state["learner"])
            history, start, clock = state["history"], state["episode"], state["clock"]
            logger.info("resuming teacher %s at episode %d", build.id, start)
        else:
            logger.warning("ignoring the checkpoint of %s; pass --resume to continue it", build.id)
    evals = [r for r in history if r["type"] == "eval"]
    eval_points = set(config.eval_points)
    recent = deque((r["return"] for r in history if r["type"] == "episode"), maxlen=100)

    def add_eval(episode: int) -> None:
        result = _evaluate_at(eval_env, learner, config, episode)
        result.update(type="eval", clock=clock)
        history.append(result)
        evals.append(result)

    episode = start
    if start == 0 and not evals:
        add_eval(0)
    # Ctrl-C leaves the last periodic checkpoint in place (a state saved mid-update would be torn).
    while episode < config.episodes:
        # --- one training episode, then one COMA update
        learner.begin_training_episode()
        epsilon = learner.epsilon
        batch, ep_return = run_episode(
            env,
            learner,
            seed=child_seed(config.seed, "train-env", episode),
            rng=make_rng(config.seed, "train-act", episode),
            explore=True,
        )
        stats = learner.update(batch)
        length = int(batch.actions.shape[0])
        clock += length
        history.append(
            {
                "type": "episode",
                "episode": episode,  # 0-based index, as in every /episode event
                "return": float(ep_return),
                "length": length,
                "epsilon": float(epsilon),
                "terminated": bool(batch.terminated),
                "stats": {k: float(v) for k, v in sorted(stats.items())},
                "clock": clock,
            }
        )
        episode += 1
        recent.append(float(ep_return))
        eval_return = None
        if episode in eval_points:
            add_eval(episode)
            eval_return = evals[-1]["mean_return"]
        if episode % checkpoint_every == 0 and episode < config.episodes:
            _save_checkpoint(checkpoint, _checkpoint_state(learner, history, episode, clock))
        if progress is not None:
            progress(
                TrainProgress(
                    episode=episode,
                    n_episodes=config.episodes,
                    epsilon=float(epsilon),
                    recent_return=float(np.mean(recent)),
                    eval_return=eval_return,
                )
            )

    # --- write the artefact
    out = build.dir
    write_teacher_files(
        out,
        learner,
        env=env,
        env_id=config.env,
        env_overrides=config.env_overrides,
        coma=config.coma,
    )
    curve = [
        {"episode": r["episode"], "mean_return": r["mean_return"], "std_return": r["std_return"]}
        for r in evals
    ]
    (out / "curve.json").write_text(json.dumps(curve, indent=1))
    with EventWriter(out / "events.mcap", metadata={"stage": "train-teacher", "id": build.id}) as w:
        for record in history:
            _write_events(w, record)
    final = evals[-1]
    build.metrics = {
        "final_eval_mean": final["mean_return"],
        "final_eval_std": final["std_return"],
        "best_eval_mean": max(r["mean_return"] for r in evals),
        "episodes": config.episodes,
        "env_steps": clock,
    }


def _checkpoint_state(
    learner: ComaLearner, history: list[dict[str, Any]], episode: int, clock: int
) -> dict[str, Any]:
    return {"learner": learner.state_dict(), "history": history, "episode": episode, "clock": clock}
