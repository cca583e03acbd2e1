"""Evaluation episodes of an advised student: no learning, no budget use, no storing.

Clean evaluation is greedy, with no teacher: the *deployed* student (its internal model, or a
memory baseline's advice memory, where they decide, else its policy) or the *policy* alone.
:func:`run_eval_episode` plays one episode; :func:`run_eval_games` (single-agent students on a
vectorised env) and :func:`run_eval_team_games` (multi-agent students with a batched actor: COMA,
SARSA) play the episodes of an evaluation point together, one forward pass per step for all of
them, with the same results per seed. ``legacy`` evaluation (:func:`run_eval_episode` with a
``teacher``) reproduces the original's mixed protocol: the internal model, else the teacher
advising for free while budget remains, else an action sampled at ε = 0 (spec §9.3).

Reads and writes nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from eaa_cli.advising.student import METHODS, EpisodeResult, Student, reflect_on_teacher
from eaa_cli.advising.teacher import Teacher
from eaa_cli.learners.policy import greedy_actions, sample_actions
from eaa_cli.seeding import make_rng
from eaa_cli.trees.memory import UNDECIDED
from eaa_cli.trees.paths import tree_inputs

__all__ = [
    "run_eval_episode",
    "run_eval_games",
    "run_eval_team_games",
    "can_play_team_games",
    "play_eval_point",
    "teacher_eval_results",
]


def run_eval_episode(
    env: Any,
    student: Student,
    *,
    seed: int,
    deployed: bool,
    teacher: Teacher | None = None,
    rng: np.random.Generator | None = None,
    follow: Sequence[float] | None = None,
) -> EpisodeResult:
    """One evaluation episode; no learning, no budget use, no storing.

    ``follow`` (per agent, default 1 each) is the probability that a decided internal-model
    action is taken (:meth:`Student.follow_probabilities`: the reuse decay γ); the coins come from
    the episode's own stream, drawn only where a probability is below 1.

    ``deployed`` uses the advice memory of a memory-based method where its rule reuses (no
    asking, nothing changes), or the internal model where it decides (an available action) and, with
    ``student.reflect_reuse``, where reflection does not reject the branch; else the greedy
    policy; otherwise the greedy policy alone. With ``teacher`` (and ``rng``) it is the original's
    mixed protocol instead: internal model, else the teacher's free advice while budget remains
    (the heuristic is still called, so its counters advance as in the original), else an action
    sampled at ε = 0.
    """
    learner = student.learner
    limit = int(env.config.episode_limit)
    n = learner.n_agents
    models = student.models if (deployed or teacher is not None) else None
    legacy = teacher is not None
    reflection = student.reflection
    reflect = reflection is not None and student.reflect_reuse  # the deployed student reflects
    memory = student.reuse if deployed and not legacy else None
    reuse_rng = make_rng(seed, "eval-reuse") if memory is not None else None
    follow_p = [1.0] * n if follow is None else [float(p) for p in follow]
    assert len(follow_p) == n, f"need one follow probability per agent; got {follow_p}"
    follow_rng = make_rng(seed, "eval-follow") if min(follow_p) < 1.0 else None
    needs_x = models is not None or (teacher is not None and teacher.tree is not None)
    obs, masks = env.reset_arrays(seed)
    learner.start_episode()
    if teacher is not None:  # legacy
        assert rng is not None, "the legacy evaluation samples actions; pass an rng"
        teacher.start_episode()
    prev = np.full(n, -1, dtype=np.int64)
    episode_return, terminated, t = 0.0, False, 0
    while t < limit:
        logits = learner.step_logits(obs)
        if legacy:
            assert rng is not None  # checked above
            actions = sample_actions(logits, masks, 0.0, rng)
        else:
            actions = greedy_actions(logits, masks)
        x = (
            tree_inputs(obs, prev, t, n_actions=student.n_actions, mode=student.input_mode)
            if needs_x
            else None
        )
        if teacher is not None:  # legacy
            teacher.see(obs, masks, x, student_logits=logits)
        proposal = actions.copy()
        for i in range(n):
            if memory is not None:  # the deployed memory baseline: reuse, never ask
                assert reuse_rng is not None  # made with the memory
                action = memory.decide(
                    i,
                    memory.key(obs[i]),
                    training=False,
                    rng=reuse_rng,
                    budget_left=1,
                    mask=masks[i],
                )
                if action is not None:
                    actions[i] = action
                continue
            if models is not None:
                assert x is not None  # needs_x
                action, _, eid = models[i].decide_one(x[i])
                if (
                    action != UNDECIDED
                    and masks[i, action] > 0
                    and not (
                        reflect
                        and reflection is not None  # reflect needs a reflection
                        and reflection.check(i, obs[i], models[i].path_feature_names(eid))
                        is not None
                    )
                    and (follow_rng is None or follow_rng.random() < follow_p[i])
                ):
                    actions[i] = action
                    continue
            if teacher is not None and teacher.budget_of(i) > 0:  # legacy
                if (
                    reflection is not None
                    and reflect_on_teacher(reflection, teacher, i, obs[i], x) is not None
                ):
                    continue  # rejected as in training: the teacher is not consulted
                advice = teacher.advise(
                    i,
                    student_action=int(proposal[i]),
                    tree_input=None if x is None else x[i],
                    training=False,
                )
                if advice is not None:
                    actions[i] = advice.action
        learner.record_actions(actions)
        if teacher is not None:  # legacy
            teacher.record(actions)
        obs, masks, reward, terminated, truncated, _ = env.step_arrays(actions)
        prev = actions
        t += 1
        episode_return += reward
        if terminated or truncated:
            break
    return EpisodeResult(
        batch=None, episode_return=float(episode_return), length=t, terminated=bool(terminated)
    )


def run_eval_games(
    vec: Any, student: Student, seeds: list[int], *, deployed: bool
) -> list[tuple[float, int]]:
    """Clean greedy evaluation episodes of a single-agent student, played at once on ``vec``.

    Game k of the vectorised env ``vec`` (``len(seeds)`` games) is reset with ``seeds[k]``; the
    episodes are those of :func:`run_eval_episode` with the same seeds and ``deployed`` (the
    internal model where it decides, else the greedy policy), stepped together: one batched
    forward pass and one batched internal-model query per step. The learner needs
    ``policy_rows(obs) -> (logits, values)``, each row's numbers bit for bit those of a batch of
    one (PPO). Returns (return, length) per seed.
    """
    learner = student.learner
    n = len(seeds)
    assert learner.n_agents == 1, "batched evaluation is for single-agent students"
    assert vec.n_games == n, f"the vector env has {vec.n_games} games for {n} seeds"
    model = student.models[0] if (deployed and student.models is not None) else None
    all_actions = np.ones((n, learner.n_actions), dtype=np.int8)
    obs = vec.reset([int(s) for s in seeds])
    prev = np.full((n, 1), -1, dtype=np.int64)
    returns = np.zeros(n, dtype=np.float64)
    lengths = np.zeros(n, dtype=np.int64)
    running = np.ones(n, dtype=bool)
    t = 0
    while running.any():
        logits, _ = learner.policy_rows(obs)  # each game's numbers as in an episode of its own
        actions = greedy_actions(logits, all_actions)
        if model is not None:
            x = tree_inputs(
                obs[:, None, :], prev, t, n_actions=student.n_actions, mode=student.input_mode
            )[:, 0, :]
            decided, _ = model.decide(x)
            actions = np.where(decided != UNDECIDED, decided, actions)
        obs, reward, terminated, truncated = vec.step(actions)
        returns += np.where(running, reward, 0.0)
        lengths += running
        running &= ~(np.asarray(terminated, bool) | np.asarray(truncated, bool))
        prev = actions[:, None]
        t += 1
    return [(float(r), int(k)) for r, k in zip(returns, lengths, strict=True)]


def can_play_team_games(student: Student) -> bool:
    """Whether :func:`run_eval_team_games` can evaluate ``student``: its learner has a batched
    actor (``start_games``) and it keeps no memory-baseline advice memory."""
    return hasattr(student.learner, "start_games") and student.reuse is None


def run_eval_team_games(
    envs: Sequence[Any],
    student: Student,
    seeds: Sequence[int],
    *,
    deployed: bool | Sequence[bool],
    follow: Sequence[float] | None = None,
) -> list[tuple[float, int]]:
    """Clean greedy evaluation episodes of a multi-agent student, stepped together.

    Game k plays on ``envs[k]`` (one env per game, each with the array fast path), reset with
    ``seeds[k]``, as the deployed student or the policy alone (``deployed``: one flag for all
    games, or one per game, so that both curves of an evaluation point are one batch). The
    episodes are those of :func:`run_eval_episode` with the same seed, ``deployed`` and
    ``follow``: the learner's batched actor (``start_games``) gives every game's logits in one
    forward pass, the internal models decide all games at once, and reflection and the follow
    coins (each game's own ``eval-follow`` stream, drawn in agent order where the internal model
    decided) are per game. Returns (return, length) per game.
    """
    learner = student.learner
    if not can_play_team_games(student):
        raise ValueError("run_eval_team_games needs a batched actor and no advice memory")
    n_games, n = len(seeds), learner.n_agents
    if len(envs) != n_games:
        raise ValueError(f"need one env per game; got {len(envs)} envs for {n_games} seeds")
    flags = (
        [bool(deployed)] * n_games if isinstance(deployed, bool) else [bool(d) for d in deployed]
    )
    if len(flags) != n_games:
        raise ValueError(f"need one deployed flag per game; got {len(flags)} for {n_games} games")
    uses_model = np.array(flags, dtype=bool)
    models = student.models if uses_model.any() else None
    reflection = student.reflection
    reflect = reflection is not None and student.reflect_reuse
    follow_p = [1.0] * n if follow is None else [float(p) for p in follow]
    if len(follow_p) != n:
        raise ValueError(f"need one follow probability per agent; got {follow_p}")
    follow_rngs = [make_rng(int(s), "eval-follow") for s in seeds] if min(follow_p) < 1.0 else None
    limit = int(envs[0].config.episode_limit) if n_games else 0
    starts = [env.reset_arrays(int(s)) for env, s in zip(envs, seeds, strict=True)]
    obs = np.stack([o for o, _ in starts]) if starts else np.zeros((0, n, 0), np.float32)
    masks = np.stack([m for _, m in starts]) if starts else np.zeros((0, n, 0), np.int8)
    actor = learner.start_games(n_games)
    prev = np.full((n_games, n), -1, dtype=np.int64)
    returns = np.zeros(n_games, dtype=np.float64)
    lengths = np.zeros(n_games, dtype=np.int64)
    running = np.ones(n_games, dtype=bool)
    games = np.arange(n_games)
    leader, following = _leaders(seeds, flags)
    # envs that replay: reset with a seed and given the same actions, they make the same steps
    shared_envs = all(getattr(e, "replayable", False) for e in envs)
    skipped = np.zeros(n_games, dtype=bool)  # games whose env skipped the steps in ``history``
    history: list[NDArray[np.int64]] = []
    rewards = np.zeros(n_games, dtype=np.float64)
    ended = np.zeros(n_games, dtype=bool)
    t = 0
    while t < limit and running.any():
        following = _still_following(actor, leader, following, running, obs, masks, prev)
        actions = greedy_actions(_step_games(actor, obs, running, leader, following), masks)
        if models is not None:
            x = tree_inputs(obs, prev, t, n_actions=student.n_actions, mode=student.input_mode)
            for i in range(n):
                decided, node = models[i].decide(x[:, i])
                available = masks[games, i, np.maximum(decided, 0)] > 0
                deciding = running & uses_model & (decided != UNDECIDED) & available
                for k in np.flatnonzero(deciding).tolist():
                    if reflect and reflection is not None:  # reflect needs a reflection
                        tested = models[i].path_feature_names(models[i].explanation_at(node[k]))
                        if reflection.check(i, obs[k, i], tested) is not None:
                            continue
                    if follow_rngs is not None and not follow_rngs[k].random() < follow_p[i]:
                        continue
                    actions[k, i] = decided[k]
        actor.record_actions(actions)
        # a follower whose action is its leader's takes the leader's step (its env is replayable)
        # without playing it; one that leaves first catches up on the steps it skipped
        copies = following & running & shared_envs
        copies[copies] = (actions[copies] == actions[leader[copies]]).all(axis=1)
        for g in np.flatnonzero(running & ~copies).tolist():
            if skipped[g]:
                for past in history:
                    envs[g].step_arrays(past[g])
                skipped[g] = False
            obs[g], masks[g], reward, terminated, truncated, _ = envs[g].step_arrays(actions[g])
            rewards[g], ended[g] = reward, terminated or truncated
        c = np.flatnonzero(copies)
        if c.size:
            obs[c], masks[c] = obs[leader[c]], masks[leader[c]]
            rewards[c], ended[c] = rewards[leader[c]], ended[leader[c]]
            skipped[c] = True
        returns += np.where(running, rewards, 0.0)
        lengths += running
        running &= ~ended
        if skipped.any():
            history.append(actions.copy())
        prev = actions
        t += 1
    return [(float(r), int(k)) for r, k in zip(returns, lengths, strict=True)]


def _leaders(
    seeds: Sequence[int], flags: list[bool]
) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """For each deployed game, the policy game of the same seed (-1: none). The two play the same
    steps until the internal model first changes an action, so the follower takes the leader's
    logits until then instead of computing them again."""
    first: dict[int, int] = {}
    for k, (s, deployed) in enumerate(zip(seeds, flags, strict=True)):
        if not deployed:
            first.setdefault(int(s), k)
    leader = np.array(
        [first.get(int(s), -1) if d else -1 for s, d in zip(seeds, flags, strict=True)],
        dtype=np.int64,
    )
    return leader, leader >= 0


def _still_following(
    actor: Any,
    leader: NDArray[np.int64],
    following: NDArray[np.bool_],
    running: NDArray[np.bool_],
    obs: NDArray[np.float32],
    masks: NDArray[np.int8],
    prev: NDArray[np.int64],
) -> NDArray[np.bool_]:
    """``following`` without the games whose step differs from their leader's (observation, masks,
    last actions, or the leader has ended); those take the leader's recurrent state, which is
    theirs (the same history up to this step)."""
    f = np.flatnonzero(following)
    if f.size == 0:
        return following
    lead = leader[f]
    same = (
        running[lead]
        & (obs[f] == obs[lead]).all(axis=(1, 2))
        & (masks[f] == masks[lead]).all(axis=(1, 2))
        & (prev[f] == prev[lead]).all(axis=1)
    )
    if same.all():
        return following
    broke = f[~same]
    actor.share_state(broke, leader[broke])
    following = following.copy()
    following[broke] = False
    return following


def _step_games(
    actor: Any,
    obs: NDArray[np.float32],
    running: NDArray[np.bool_],
    leader: NDArray[np.int64],
    following: NDArray[np.bool_],
) -> NDArray[np.floating[Any]]:
    """Every game's logits of this step: computed for the running games that follow no leader,
    copied for the followers, zeros for the games that have ended (their actions are unused)."""
    stepping = np.flatnonzero(running & ~following)
    if stepping.size == running.size:
        logits: NDArray[np.floating[Any]] = actor.step_logits(obs)
        return logits
    own = actor.step_logits(obs, stepping)
    logits = np.zeros((running.size, *own.shape[1:]), dtype=own.dtype)
    logits[stepping] = own
    copied = np.flatnonzero(following & running)
    logits[copied] = logits[leader[copied]]
    return logits


def _play(
    student: Student,
    env: Any,
    seeds: list[int],
    *,
    deployed: bool,
    vec: Any = None,
    follow: list[float] | None = None,
) -> list[tuple[float, int]]:
    decaying = follow is not None and min(follow) < 1.0
    if vec is not None and not decaying:  # the same episodes, stepped together
        return run_eval_games(vec, student, seeds, deployed=deployed)
    out = []
    for s in seeds:
        res = run_eval_episode(env, student, seed=s, deployed=deployed, follow=follow)
        out.append((res.episode_return, res.length))
    return out


def play_eval_point(
    student: Student,
    env: Any,
    seeds: list[int],
    *,
    with_deployed: bool,
    vec: Any = None,
    team_envs: list[Any] | None = None,
    follow: list[float] | None = None,
) -> tuple[list[tuple[float, int]], list[tuple[float, int]]]:
    """The (policy, deployed) results, (return, length) per seed, of one evaluation point.

    The deployed results are the policy's when the student has no internal model
    (``with_deployed`` False). The episodes are those of :func:`run_eval_episode` with these
    seeds, stepped together where the student allows it: on ``vec`` (a single-agent student's
    vectorised env) or on ``team_envs`` (a batched actor's envs, one per game: the policy's games,
    then the deployed ones); else one at a time on ``env``.
    """
    n = len(seeds)
    if team_envs is not None:
        flags = [False] * n + [True] * n if with_deployed else [False] * n
        both = run_eval_team_games(
            team_envs[: len(flags)],
            student,
            seeds * (2 if with_deployed else 1),
            deployed=flags,
            follow=follow,
        )
        return both[:n], both[n:] if with_deployed else both
    policy = _play(student, env, seeds, deployed=False, vec=vec)
    if not with_deployed:
        return policy, policy
    return policy, _play(student, env, seeds, deployed=True, vec=vec, follow=follow)


def teacher_eval_results(
    policy: Any, env: Any, seeds: list[int], *, vec: Any = None, team_envs: list[Any] | None = None
) -> list[tuple[float, int]]:
    """(return, length) of a teacher's greedy ``policy`` on evaluation episodes ``seeds``: the
    reference a student evaluated on the same episodes is measured against.

    ``policy`` is a teacher's network (any learner with the step interface); it is played as a
    student without a teacher or an internal model would be, stepped together on ``vec`` or
    ``team_envs`` where its learner allows it. It must not be in the middle of an episode (the
    one-at-a-time path restarts its recurrent state).
    """
    agents = tuple(env.possible_agents)
    alone = Student(
        learner=policy,
        agents=agents,
        method=METHODS.get("none"),
        n_features=env.obs_dim,
        n_actions=env.n_actions,
        input_mode="obs",
    )
    batched_vec = vec if hasattr(policy, "policy_rows") else None
    batched_team = team_envs if can_play_team_games(alone) else None
    return play_eval_point(
        alone, env, seeds, with_deployed=False, vec=batched_vec, team_envs=batched_team
    )[0]
