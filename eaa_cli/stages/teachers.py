"""Teacher artefacts: how a trained (or imported) teacher is written to and read from the store.

A ``teacher`` artefact holds ``policy.pt`` (torch state dicts of the learner's networks, or
SARSA's weight tables), ``teacher.json`` (learner name and hyperparameters, env id and config,
dimensions, feature and action names) and, when trained here, the learning curve and the event
log. Every payload is hash-checked by the store before it is loaded.

Which learner an env is trained with by default is decided here, by env family
(:data:`DEFAULT_LEARNERS`: USAR → COMA, Pacman → PPO, HFO → SARSA); a learner's hyperparameters
are one config dataclass (:data:`LEARNER_CONFIGS`), and the config's type picks the learner in
:func:`make_learner`.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from eaa_cli.envs import make, spec
from eaa_cli.errors import ConfigError
from eaa_cli.learners.coma import ComaConfig, ComaLearner
from eaa_cli.learners.exported import LEARNER_NAME as EXPORTED
from eaa_cli.learners.exported import ExportedPolicy
from eaa_cli.learners.policy import evaluate as policy_evaluate
from eaa_cli.learners.ppo import PPOConfig, PPOLearner
from eaa_cli.learners.sarsa import SarsaConfig, SarsaLearner
from eaa_cli.seeding import child_seed
from eaa_cli.store import ArtifactStore, Manifest

__all__ = [
    "DEFAULT_LEARNERS",
    "LEARNER_CONFIGS",
    "LoadedTeacher",
    "default_learner",
    "learner_name",
    "write_teacher_files",
    "load_teacher",
    "learner_from_info",
    "make_learner",
    "env_info",
    "store_imported_teacher",
    "POLICY_FILE",
    "INFO_FILE",
    "EXPORTED_POLICY_FILE",
]

POLICY_FILE = "policy.pt"
INFO_FILE = "teacher.json"
EXPORTED_POLICY_FILE = "policy.pt2"
"""an imported teacher's ``torch.export`` program (``eaa import-teacher``), in place of policy.pt"""

DEFAULT_LEARNERS: dict[str, str] = {"usar": "coma", "pacman": "ppo", "hfo": "sarsa"}
"""The learner each env family is trained with (DESIGN.md §7)."""

LEARNER_CONFIGS: dict[str, type] = {"coma": ComaConfig, "ppo": PPOConfig, "sarsa": SarsaConfig}
"""Learner name → its hyperparameter dataclass."""


def default_learner(env_id: str) -> str:
    """The learner an env's teachers and students use unless one is named: the env's own
    (``EnvSpec.learner``), else its family's (:data:`DEFAULT_LEARNERS`)."""
    env_spec = spec(env_id)
    if env_spec.learner:
        if env_spec.learner not in LEARNER_CONFIGS:
            raise ConfigError(
                f"env {env_id!r} is registered with learner {env_spec.learner!r}; "
                f"EnvSpec(learner=...) must be one of {', '.join(LEARNER_CONFIGS)}"
            )
        return env_spec.learner
    if env_spec.family not in DEFAULT_LEARNERS:
        raise ConfigError(
            f"env {env_id!r} (family {env_spec.family!r}) has no default learner; pass one of "
            f"{', '.join(LEARNER_CONFIGS)}, or register it with EnvSpec(learner=...)"
        )
    return DEFAULT_LEARNERS[env_spec.family]


def learner_name(config: Any) -> str:
    """``"coma"``, ``"ppo"`` or ``"sarsa"`` for a learner config instance."""
    for name, cls in LEARNER_CONFIGS.items():
        if isinstance(config, cls):
            return name
    raise TypeError(f"not a learner config: {config!r}")


@dataclass(frozen=True)
class LoadedTeacher:
    """A teacher read back from the store: its learner (weights loaded), env id and manifest."""

    learner: Any
    """a :class:`ComaLearner`, :class:`PPOLearner` or :class:`SarsaLearner`, or the
    :class:`ExportedPolicy` of an imported teacher (a step policy that does not learn)"""
    env_id: str
    env_overrides: dict[str, Any]
    manifest: Manifest

    def make_env(self) -> Any:
        """A fresh instance of the env the teacher was trained on."""
        return make(self.env_id, **self.env_overrides)


def make_learner(
    env: Any, config: ComaConfig | PPOConfig | SarsaConfig, seed: int
) -> ComaLearner | PPOLearner | SarsaLearner:
    """A fresh learner sized for ``env``; the config's type picks COMA, PPO or SARSA."""
    if isinstance(config, PPOConfig):
        return PPOLearner(env.obs_dim, env.n_actions, config, seed=seed)
    if isinstance(config, SarsaConfig):
        return SarsaLearner(
            env.obs_dim, env.n_actions, config, n_agents=len(env.possible_agents), seed=seed
        )
    return ComaLearner(
        config,
        obs_dim=env.obs_dim,
        state_dim=env.state_dim,
        n_actions=env.n_actions,
        n_agents=len(env.possible_agents),
        seed=seed,
    )


def learner_info(learner: ComaLearner | PPOLearner | SarsaLearner, env: Any) -> dict[str, Any]:
    """The description of a learner and its env that rebuilds it (see :func:`learner_from_info`)."""
    name = learner_name(learner.config)
    info: dict[str, Any] = {"learner": name, name: asdict(learner.config), **env_info(env)}
    if name == "coma":
        info["state_dim"] = env.state_dim
    return info


def env_info(env: Any) -> dict[str, Any]:
    """The sizes and names of ``env`` that a ``teacher.json`` records."""
    return {
        "obs_dim": env.obs_dim,
        "n_actions": env.n_actions,
        "agents": list(env.possible_agents),
        "feature_names": list(env.feature_names),
        "action_names": list(env.action_names),
    }


def write_teacher_files(
    out_dir: Path,
    learner: ComaLearner | PPOLearner | SarsaLearner,
    *,
    env: Any,
    env_id: str,
    env_overrides: dict[str, Any],
) -> None:
    """Write ``policy.pt`` and ``teacher.json`` for ``learner`` into a build directory."""
    torch.save(learner.policy_state_dict(), out_dir / POLICY_FILE)
    info = {"env": env_id, "env_overrides": env_overrides, **learner_info(learner, env)}
    (out_dir / INFO_FILE).write_text(json.dumps(info, indent=1, sort_keys=True))


def learner_from_info(
    info: dict[str, Any], policy: dict[str, Any]
) -> ComaLearner | PPOLearner | SarsaLearner:
    """A learner rebuilt from a ``teacher.json``-style description and its ``policy.pt``."""
    name = info.get("learner", "coma")
    learner: ComaLearner | PPOLearner | SarsaLearner
    if name == "ppo":
        learner = PPOLearner(info["obs_dim"], info["n_actions"], PPOConfig(**info["ppo"]), seed=0)
    elif name == "sarsa":
        learner = SarsaLearner(
            info["obs_dim"],
            info["n_actions"],
            SarsaConfig(**info["sarsa"]),
            n_agents=len(info["agents"]),
            seed=0,
        )
    else:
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
    learner: Any
    if info.get("learner") == EXPORTED:  # eaa import-teacher: a torch.export program
        learner = ExportedPolicy.load(
            store.file(manifest, EXPORTED_POLICY_FILE),
            n_agents=len(info["agents"]),
            obs_dim=info["obs_dim"],
            n_actions=info["n_actions"],
        )
    else:
        state = torch.load(store.file(manifest, POLICY_FILE), weights_only=True, map_location="cpu")
        learner = learner_from_info(info, state)
    return LoadedTeacher(
        learner=learner,
        env_id=info["env"],
        env_overrides=dict(info.get("env_overrides", {})),
        manifest=manifest,
    )


def store_imported_teacher(
    store: ArtifactStore,
    *,
    stage: str,
    hashed: dict[str, Any],
    env: Any,
    policy: Any,
    write: Callable[[Path], None],
    eval_episodes: int,
    seed: int,
    source: str,
    name: str | None,
    force: bool,
    command: list[str] | None,
) -> Manifest:
    """Store a teacher that was not trained here (``import-legacy-teacher``, ``import-teacher``).

    ``hashed`` is the config the id hashes, ``write(build_dir)`` writes the teacher's files, and
    the metrics get a greedy evaluation of ``policy`` (a step policy) in ``env`` over
    ``eval_episodes`` episodes seeded by ``seed``, and the ``source`` it came from.
    """
    started = time.perf_counter()
    with store.build(
        kind="teacher",
        stage=stage,
        config=hashed,
        inputs=[],
        seed=seed,
        command=command or [],
        name=name,
        force=force,
    ) as build:
        if not build.reused:
            write(build.dir)
            returns = policy_evaluate(
                env,
                policy,
                n_episodes=eval_episodes,
                seed=child_seed(seed, "evaluate"),
                greedy=True,
            )
            build.metrics = {
                "final_eval_mean": float(np.mean(returns)),
                "final_eval_std": float(np.std(returns)),
                "source": source,
            }
            build.wall_time_s = time.perf_counter() - started
    return store.finish(build, name)
