"""The pipeline on HFO: a SARSA teacher, its trees, advised SARSA students (per-agent budget)."""

from __future__ import annotations

import pytest

from eaa_cli.events import read_events, summarize
from eaa_cli.stages.advise import AdviseConfig, advise, load_run
from eaa_cli.stages.distill import DistillConfig, distill
from eaa_cli.stages.train_teacher import TrainTeacherConfig, train_teacher
from eaa_cli.store import ArtifactStore

SMALL = {"episodes": 30, "eval_every": 15, "eval_episodes": 4}


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> ArtifactStore:
    st = ArtifactStore(tmp_path_factory.mktemp("store"))
    teacher = train_teacher(
        TrainTeacherConfig(env="hfo-2v2", episodes=150, eval_every=150, eval_episodes=5), st
    )
    st.set_name("hfo-teacher", teacher.id)
    distill(
        DistillConfig(
            iterations=2,
            samples=600,
            teacher_episodes=10,
            rollouts=5,
            heldout_episodes=5,
            eval_episodes=5,
        ),
        teacher.id,
        st,
        name="hfo-tree",
    )
    return st


def test_aa_spends_each_agents_own_budget_at_decision_epochs_only(store: ArtifactStore) -> None:
    m = advise(
        AdviseConfig(method="aa", heuristic="early", budget=40, **SMALL),
        "hfo-teacher",
        "hfo-tree",
        store,
    )
    assert m.config["settings"]["family"] == "hfo"
    assert m.metrics["budget"] == 80 and m.metrics["budget_per_agent"] == 40
    s = summarize(store.file(m, "events.mcap"))
    assert s["advice_per_agent"] == {"offense_7": 40, "offense_11": 40}
    assert m.metrics["budget_left"] == 0
    # every piece of advice is one of the three decision actions (SHOOT, DRIBBLE, PASS)
    advice = [e for _, e in read_events(store.file(m, "events.mcap"), topics="/advice")]
    assert {e["teacher_action"] for e in advice} <= {0, 1, 2}
    assert {e["executed_action"] for e in advice} <= {0, 1, 2}


def test_eaa_on_hfo_stores_explanations_and_reloads(store: ArtifactStore) -> None:
    m = advise(
        AdviseConfig(method="eaa", heuristic="early", **SMALL), "hfo-teacher", "hfo-tree", store
    )
    assert m.config["budget"] is None and m.metrics["budget_per_agent"] == 300  # HFO default
    assert m.config["threshold"] is None and m.config["alternative_every"] == 5
    assert m.metrics["n_explanations"] > 0
    assert "sarsa" in m.config and "coma" not in m.config and "ppo" not in m.config
    run = load_run(store, m.id)
    assert type(run.student.learner).__name__ == "SarsaLearner"
    assert run.student.model_sizes == [
        m.metrics["internal_model_size_offense_7"],
        m.metrics["internal_model_size_offense_11"],
    ]


def test_hfo_defaults_come_from_the_spec() -> None:
    cfg = AdviseConfig(heuristic="importance")
    settings = cfg.settings("hfo")
    assert (settings.budget, settings.threshold, settings.episodes) == (300, 0.7, 2000)
    assert AdviseConfig(heuristic="mistake").settings("hfo").threshold == 0.3


def test_eval_games_stepped_together_are_the_hfo_episodes_played_one_at_a_time(
    store: ArtifactStore,
) -> None:
    """The SARSA students' evaluation games (both curves in one batch) give every seed the
    return and length of its own episode."""
    from eaa_cli.advising.evaluation import (
        can_play_team_games,
        run_eval_episode,
        run_eval_team_games,
    )
    from eaa_cli.envs import make

    m = advise(
        AdviseConfig(method="eaa", heuristic="mistake", **SMALL), "hfo-teacher", "hfo-tree", store
    )
    run = load_run(store, m.id)
    assert can_play_team_games(run.student) and sum(run.student.model_sizes) > 0
    seeds = [11, 12, 13, 14, 15]
    flags = [False] * len(seeds) + [True] * len(seeds)
    envs = [make(run.env_id, **run.env_overrides) for _ in flags]
    together = run_eval_team_games(envs, run.student, seeds * 2, deployed=flags)
    one = make(run.env_id, **run.env_overrides)
    alone = [
        (res.episode_return, res.length)
        for res in (
            run_eval_episode(one, run.student, seed=s, deployed=d)
            for d, s in zip(flags, seeds * 2, strict=True)
        )
    ]
    assert together == alone
    assert max(n for _, n in alone) > 1
    # the simulator replays (a deployed game may skip its twin's cycles); a real server does not
    from eaa_cli.envs.hfo.server import HfoServerEnv

    assert envs[0].replayable and not getattr(HfoServerEnv, "replayable", False)
    unshared = [make(run.env_id, **run.env_overrides) for _ in flags]
    for env in unshared:
        env.replayable = False
    assert run_eval_team_games(unshared, run.student, seeds * 2, deployed=flags) == alone
