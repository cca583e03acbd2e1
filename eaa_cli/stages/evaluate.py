"""Stage ``evaluate``: run a stored policy greedily on an env and report its returns.

Reads: a ``teacher``, ``tree`` or ``run`` artefact (a run's final student acts as deployed: its
internal model where it decides, else its own policy). Writes nothing: an
evaluation is cheap and is printed, not stored. Evaluation is clean: no exploration, no teacher, the
greedy action among the available ones.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from eaa_cli.envs import make
from eaa_cli.errors import ConfigError, WrongArtifactKindError
from eaa_cli.learners.policy import evaluate as policy_evaluate
from eaa_cli.seeding import child_seed, single_threaded
from eaa_cli.stages.teachers import load_teacher
from eaa_cli.store import ArtifactStore, Manifest

__all__ = ["EvalReport", "evaluate_artifact", "target_env"]


@dataclass(frozen=True)
class EvalReport:
    """Greedy returns of one artefact on one env."""

    artifact_id: str
    kind: str
    env: str
    n_episodes: int
    seed: int
    mean_return: float
    std_return: float
    min_return: float
    max_return: float
    returns: list[float]

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def target_env(
    manifest: Manifest,
    trained_on: str,
    overrides: dict[str, Any],
    model_dims: tuple[int, int],
    env_id: str | None,
) -> tuple[Any, str]:
    """The env a policy trained on ``trained_on`` is evaluated in (default: its own) and its id.

    The training overrides apply only to the policy's own env. Raises ConfigError when the
    policy's observation/action sizes ``model_dims`` do not fit the env.
    """
    env_id = env_id or trained_on
    env = make(env_id, **(overrides if env_id == trained_on else {}))
    obs_dim, n_actions = model_dims
    if (env.obs_dim, env.n_actions) != (obs_dim, n_actions):
        raise ConfigError(
            f"{manifest.kind} {manifest.id} was trained on {trained_on} (obs {obs_dim}, "
            f"{n_actions} actions) and cannot act in {env_id} (obs {env.obs_dim}, "
            f"{env.n_actions} actions); pass an --env with the same layout"
        )
    return env, env_id


_Evaluated = tuple[Manifest, str, Sequence[float] | NDArray[np.float64]]
# (the artefact's manifest, the env id evaluated in, the episode returns)


def _evaluate_teacher(
    store: ArtifactStore, ref: str, env_id: str | None, n_episodes: int, seed: int
) -> _Evaluated:
    teacher = load_teacher(store, ref)
    learner = teacher.learner
    env, env_id = target_env(
        teacher.manifest,
        teacher.env_id,
        teacher.env_overrides,
        (learner.obs_dim, learner.n_actions),
        env_id,
    )
    returns = policy_evaluate(env, learner, n_episodes=n_episodes, seed=seed, greedy=True)
    return teacher.manifest, env_id, returns


def _evaluate_tree(
    store: ArtifactStore, ref: str, env_id: str | None, n_episodes: int, seed: int
) -> _Evaluated:
    """Run a distilled tree policy: per agent, the leaf's top action among the AVAILABLE actions.

    Masked fallback: when the leaf gives probability 0 to every available action, the lowest-index
    available action is taken (``trees.paths.masked_greedy``), so the policy is deterministic and
    never plays an illegal action. Episodes use the same seeds as a teacher's evaluation, so
    ``eaa evaluate TREE`` and ``eaa evaluate TEACHER`` with one ``--seed`` play the same starts.
    """
    from eaa_cli.stages.distill import load_tree
    from eaa_cli.trees.viper import evaluate_policy

    tree = load_tree(store, ref)
    env, env_id = target_env(
        tree.manifest,
        tree.env_id,
        tree.env_overrides,
        (tree.policy.obs_dim, tree.policy.n_actions),
        env_id,
    )
    returns = evaluate_policy(env, tree.policy, n_episodes=n_episodes, seed=seed)
    return tree.manifest, env_id, returns


def _evaluate_run(
    store: ArtifactStore, ref: str, env_id: str | None, n_episodes: int, seed: int
) -> _Evaluated:
    """A run's final student as deployed: its internal model where it decides (and its reuse decay
    lets it), else its policy."""
    from eaa_cli.advising.evaluation import run_eval_episode
    from eaa_cli.stages.advise import load_run

    run = load_run(store, ref)
    learner = run.student.learner
    env, env_id = target_env(
        run.manifest, run.env_id, run.env_overrides, (learner.obs_dim, learner.n_actions), env_id
    )
    returns = [
        run_eval_episode(
            env,
            run.student,
            seed=child_seed(seed, "coma-eval", k),
            deployed=True,
            follow=run.follow,
        ).episode_return
        for k in range(n_episodes)
    ]
    return run.manifest, env_id, returns


EVALUATORS: dict[str, Callable[[ArtifactStore, str, str | None, int, int], _Evaluated]] = {
    "teacher": _evaluate_teacher,
    "tree": _evaluate_tree,
    "run": _evaluate_run,
}


@single_threaded()
def evaluate_artifact(
    store: ArtifactStore,
    ref: str,
    *,
    env: str | None = None,
    n_episodes: int = 100,
    seed: int = 0,
) -> EvalReport:
    """Evaluate the artefact ``ref`` greedily for ``n_episodes`` on ``env`` (default: its own)."""
    if n_episodes < 1:
        raise ConfigError(f"'episodes' must be an int >= 1; got {n_episodes}.")
    manifest = store.resolve(ref)
    evaluator = EVALUATORS.get(manifest.kind)
    if evaluator is None:
        raise WrongArtifactKindError(
            f"artefact {manifest.id} is a {manifest.kind}, which cannot be evaluated; pass one of "
            f"the kinds {', '.join(EVALUATORS)} (list them with `eaa artifacts list`)"
        )
    manifest, env_id, returns = evaluator(store, ref, env, n_episodes, child_seed(seed, "evaluate"))
    returns = np.asarray(returns, dtype=float)
    return EvalReport(
        artifact_id=manifest.id,
        kind=manifest.kind,
        env=env_id,
        n_episodes=n_episodes,
        seed=seed,
        mean_return=float(returns.mean()),
        std_return=float(returns.std()),
        min_return=float(returns.min()),
        max_return=float(returns.max()),
        returns=[float(r) for r in returns],
    )
