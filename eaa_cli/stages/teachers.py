"""Teacher artefacts: how a trained (or imported) teacher is written to and read from the store.

A ``teacher`` artefact holds ``policy.pt`` (torch state dicts of the learner's networks),
``teacher.json`` (learner name, env id and config, dimensions, feature and action names) and, when
trained here, the learning curve and the event log. Every payload is hash-checked by the store
before it is loaded.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch

from eaa_cli.envs import make
from eaa_cli.learners.coma import ComaConfig, ComaLearner
from eaa_cli.store import ArtifactStore, Manifest

__all__ = [
    "LoadedTeacher",
    "write_teacher_files",
    "load_teacher",
    "learner_from_info",
    "make_learner",
]

POLICY_FILE = "policy.pt"
INFO_FILE = "teacher.json"


@dataclass(frozen=True)
class LoadedTeacher:
    """A teacher read back from the store: its learner (weights loaded), env id and manifest."""

    learner: ComaLearner
    env_id: str
    env_overrides: dict[str, Any]
    manifest: Manifest

    def make_env(self):
        """A fresh instance of the env the teacher was trained on."""
        return make(self.env_id, **self.env_overrides)


def make_learner(env, coma: ComaConfig, seed: int) -> ComaLearner:
    """A fresh COMA learner sized for ``env``."""
    return ComaLearner(
        coma,
        obs_dim=env.obs_dim,
        state_dim=env.state_dim,
        n_actions=env.n_actions,
        n_agents=len(env.possible_agents),
        seed=seed,
    )


def write_teacher_files(
    out_dir: Path,
    learner: ComaLearner,
    *,
    env,
    env_id: str,
    env_overrides: dict[str, Any],
    coma: ComaConfig,
) -> None:
    """Write ``policy.pt`` and ``teacher.json`` for ``learner`` into a build directory."""
    torch.save(learner.policy_state_dict(), out_dir / POLICY_FILE)
    info = {
        "learner": "coma",
        "env": env_id,
        "env_overrides": env_overrides,
        "coma": asdict(coma),
        "obs_dim": env.obs_dim,
        "state_dim": env.state_dim,
        "n_actions": env.n_actions,
        "agents": list(env.possible_agents),
        "feature_names": list(env.feature_names),
        "action_names": list(env.action_names),
    }
    (out_dir / INFO_FILE).write_text(json.dumps(info, indent=1, sort_keys=True))


def learner_from_info(info: dict[str, Any], policy: dict[str, Any]) -> ComaLearner:
    """A COMA learner rebuilt from a ``teacher.json``-style description and its ``policy.pt``."""
    learner = ComaLearner(
        ComaConfig(**info["coma"]),
        obs_dim=info["obs_dim"],
        state_dim=info["state_dim"],
        n_actions=info["n_actions"],
        n_agents=len(info["agents"]),
        seed=0,
    )
    learner.load_policy_state_dict(policy)
    return learner


def load_teacher(store: ArtifactStore, ref: str) -> LoadedTeacher:
    """Resolve ``ref`` to a teacher artefact, verify its payloads and load its learner."""
    manifest = store.resolve(ref, kind="teacher")
    info = json.loads(store.file(manifest, INFO_FILE).read_text())
    policy = torch.load(store.file(manifest, POLICY_FILE), weights_only=True, map_location="cpu")
    return LoadedTeacher(
        learner=learner_from_info(info, policy),
        env_id=info["env"],
        env_overrides=dict(info.get("env_overrides", {})),
        manifest=manifest,
    )
