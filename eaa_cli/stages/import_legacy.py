"""Stage ``import-legacy-teacher``: store the original authors' COMA weights as a teacher.

Reads: a directory with the original release's ``rnn_params.pkl`` (actor) and ``critic_params.pkl``
(critic), torch state dicts saved on a GPU. Writes (kind ``teacher``): ``policy.pt``,
``teacher.json`` and a greedy evaluation in the metrics. The artefact id hashes the two files'
contents, not their path.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from eaa_cli.envs import make, spec
from eaa_cli.errors import ConfigError
from eaa_cli.learners.coma import ComaLearner
from eaa_cli.seeding import single_threaded
from eaa_cli.stages.teachers import store_imported_teacher, write_teacher_files
from eaa_cli.store import ArtifactStore, Manifest, file_sha256

__all__ = ["ImportLegacyConfig", "import_legacy_teacher"]

ACTOR_FILE = "rnn_params.pkl"
CRITIC_FILE = "critic_params.pkl"


@dataclass(frozen=True, kw_only=True)
class ImportLegacyConfig:
    """Where the original weights are and which env they act in."""

    path: Path
    """directory holding rnn_params.pkl and critic_params.pkl"""
    env: str = "usar-4room-norubble"
    """registered env id the weights act in"""
    eval_episodes: int = 300
    """greedy episodes for the stored evaluation"""
    seed: int = 0
    """seed of the evaluation episodes"""

    def __post_init__(self) -> None:
        spec(self.env)
        for name in (ACTOR_FILE, CRITIC_FILE):
            if not (Path(self.path) / name).is_file():
                raise ConfigError(
                    f"{Path(self.path) / name} not found; pass the directory that holds the "
                    f"original {ACTOR_FILE} and {CRITIC_FILE} (e.g. .../Simple_4_Room/no_rubble)"
                )
        if self.eval_episodes < 1:
            raise ConfigError(f"'eval_episodes' must be an int >= 1; got {self.eval_episodes}.")


def _load_state(path: Path) -> dict[str, torch.Tensor]:
    try:
        state: dict[str, torch.Tensor] = torch.load(path, weights_only=True, map_location="cpu")
        return state
    except Exception as exc:  # a corrupt or non-torch file is user input, not a bug
        raise ConfigError(
            f"{path} is not a torch state dict ({exc.__class__.__name__}); "
            f"pass the original release's files unchanged"
        ) from None


@single_threaded()
def import_legacy_teacher(
    config: ImportLegacyConfig,
    store: ArtifactStore,
    *,
    name: str | None = None,
    force: bool = False,
    command: list[str] | None = None,
) -> Manifest:
    """Store the legacy weights in ``config.path`` as a teacher for ``config.env``."""
    path = Path(config.path)
    actor_state, critic_state = _load_state(path / ACTOR_FILE), _load_state(path / CRITIC_FILE)
    env = make(config.env)
    try:
        learner = ComaLearner.from_legacy(
            actor_state,
            critic_state,
            obs_dim=env.obs_dim,
            state_dim=env.state_dim,
            n_actions=env.n_actions,
        )
    except RuntimeError as exc:  # shape mismatch from load_state_dict
        raise ConfigError(
            f"the weights in {path} do not fit {config.env} (obs {env.obs_dim}, "
            f"{env.n_actions} actions): {str(exc).splitlines()[0]}; pass the matching --env"
        ) from None
    hashed = {
        "env": config.env,
        "actor_sha256": file_sha256(path / ACTOR_FILE),
        "critic_sha256": file_sha256(path / CRITIC_FILE),
        "eval_episodes": config.eval_episodes,
        "seed": config.seed,
    }
    return store_imported_teacher(
        store,
        stage="import-legacy-teacher",
        hashed=hashed,
        env=env,
        policy=learner,
        write=lambda out: write_teacher_files(
            out, learner, env=env, env_id=config.env, env_overrides={}
        ),
        eval_episodes=config.eval_episodes,
        seed=config.seed,
        source=str(path),
        name=name,
        force=force,
        command=command,
    )
