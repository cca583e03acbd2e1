"""Stage ``import-teacher``: store a policy trained anywhere (a ``torch.export`` program) as a
teacher.

Reads: one ``.pt2`` file written by ``torch.export.save``, mapping ``(n_agents, obs_dim)``
float32 observations of the env to ``(n_agents, n_actions)`` logits (see
:mod:`eaa_cli.learners.exported`). Writes (kind ``teacher``): ``policy.pt2`` (the file,
unchanged), ``teacher.json`` and a greedy evaluation in the metrics. The artefact id hashes the
program (graph, weights and constants: :meth:`ExportedPolicy.digest`) and the env, not the file's
name or bytes, and ``policy.pt2`` is the program saved again under that name, so one program
imported from any file gives the same artefact, byte for byte. The program is run once on a
reset state before anything is written, so a policy of the wrong shape is refused with one line.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from eaa_cli.envs import make, spec
from eaa_cli.errors import ConfigError, check_int
from eaa_cli.learners.exported import LEARNER_NAME, ExportedPolicy
from eaa_cli.seeding import child_seed, single_threaded
from eaa_cli.stages.teachers import (
    EXPORTED_POLICY_FILE,
    INFO_FILE,
    env_info,
    store_imported_teacher,
)
from eaa_cli.store import ArtifactStore, Manifest

__all__ = ["ImportTeacherConfig", "import_teacher"]


@dataclass(frozen=True, kw_only=True)
class ImportTeacherConfig:
    """Which program to import, the env it acts in and how to evaluate it."""

    policy: Path
    """a ``torch.export`` program (``torch.export.save``), usually ``*.pt2``"""
    env: str
    """registered env id the policy acts in"""
    eval_episodes: int = 300
    """greedy episodes for the stored evaluation"""
    seed: int = 0
    """seed of the evaluation episodes"""

    def __post_init__(self) -> None:
        spec(self.env)
        if not Path(self.policy).is_file():
            raise ConfigError(
                f"{self.policy} not found; pass the file written by torch.export.save"
            )
        check_int("eval_episodes", self.eval_episodes, minimum=1)
        check_int("seed", self.seed, minimum=0)


@single_threaded()
def import_teacher(
    config: ImportTeacherConfig,
    store: ArtifactStore,
    *,
    name: str | None = None,
    force: bool = False,
    command: list[str] | None = None,
) -> Manifest:
    """Store the program in ``config.policy`` as a teacher for ``config.env``.

    Raises
    ------
    ConfigError : the file is not a ``torch.export`` program, or it does not map the env's
        observations to logits of the env's shape (checked before anything is written).

    Examples
    --------
    >>> import torch                                                            # doctest: +SKIP
    >>> torch.export.save(torch.export.export(policy, (torch.zeros(2, 16),)), "policy.pt2")
    >>> m = import_teacher(ImportTeacherConfig(policy=Path("policy.pt2"), env="usar-4room"),
    ...                    ArtifactStore("artifacts"))
    >>> m.metrics["final_eval_mean"]                                          # doctest: +SKIP
    """
    path = Path(config.policy)
    env = make(config.env)
    sizes = {"n_agents": len(env.possible_agents), "obs_dim": env.obs_dim}
    policy = ExportedPolicy.load(path, n_actions=env.n_actions, **sizes)
    obs, _ = env.reset_arrays(seed=child_seed(config.seed, "check"))
    policy.check(obs, source=str(path))
    hashed: dict[str, Any] = {
        "env": config.env,
        "program_sha256": policy.digest(),
        "eval_episodes": config.eval_episodes,
        "seed": config.seed,
    }

    def write(out: Path) -> None:
        policy.save(out / EXPORTED_POLICY_FILE)
        info = {"env": config.env, "env_overrides": {}, "learner": LEARNER_NAME, **env_info(env)}
        (out / INFO_FILE).write_text(json.dumps(info, indent=1, sort_keys=True))

    return store_imported_teacher(
        store,
        stage="import-teacher",
        hashed=hashed,
        env=env,
        policy=policy,
        write=write,
        eval_episodes=config.eval_episodes,
        seed=config.seed,
        source=str(path),
        name=name,
        force=force,
        command=command,
    )
