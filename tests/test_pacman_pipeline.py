"""The whole pipeline on Pacman: a PPO teacher, its tree, advised PPO students, through the stages.

Tiny configs (a few iterations of a small network) keep this fast; the paper-scale numbers are in
the README. What is checked is behaviour: the artefacts, the per-env defaults, the budget and the
event log, the PPO update inside episodes, batched evaluation = sequential evaluation, resume and
determinism, and the one-line errors.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from eaa_cli.advising.evaluation import run_eval_episode, run_eval_games
from eaa_cli.advising.heuristics import HeuristicConfig, make_heuristic
from eaa_cli.advising.student import METHODS, Student
from eaa_cli.advising.teacher import Teacher
from eaa_cli.envs import make, make_vec
from eaa_cli.errors import ConfigError
from eaa_cli.events import open_log, summarize
from eaa_cli.learners.ppo import PPOConfig, PPOLearner
from eaa_cli.seeding import child_seed
from eaa_cli.stages.advise import AdviseConfig, advise, load_run
from eaa_cli.stages.distill import DistillConfig, distill, load_tree
from eaa_cli.stages.teachers import load_teacher
from eaa_cli.stages.train_teacher import TrainTeacherConfig, train_teacher
from eaa_cli.store import ArtifactStore

TINY_PPO = PPOConfig(
    n_envs=4,
    rollout_fragment_length=50,
    train_batch_size=200,
    sgd_minibatch_size=100,
    num_sgd_iter=2,
    hidden=32,
)
TEACHER = TrainTeacherConfig(
    env="pacman-classic", iterations=4, eval_every=2, eval_episodes=4, seed=3, ppo=TINY_PPO
)
STUDENT_PPO = PPOConfig(
    n_envs=1,
    rollout_fragment_length=300,
    train_batch_size=300,
    sgd_minibatch_size=100,
    num_sgd_iter=1,
    hidden=32,
)
SMALL_RUN = {"episodes": 12, "eval_every": 6, "eval_episodes": 3, "ppo": STUDENT_PPO}


def hashes(manifest) -> dict[str, str]:
    return {path: out["sha256"] for path, out in manifest.outputs.items()}


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> ArtifactStore:
    st = ArtifactStore(tmp_path_factory.mktemp("pacman"))
    teacher = train_teacher(TEACHER, st, name="pac-teacher")
    distill(
        DistillConfig(
            iterations=2,
            samples=500,
            teacher_episodes=6,
            rollouts=4,
            heldout_episodes=4,
            eval_episodes=4,
        ),
        teacher.id,
        st,
        name="pac-tree",
    )
    return st


def test_ppo_teacher_artefact_curve_and_events(store: ArtifactStore) -> None:
    m = store.resolve("pac-teacher")
    assert m.config["learner"] == "ppo" and m.config["iterations"] == 4
    assert "episodes" not in m.config and "coma" not in m.config  # only the chosen learner
    info = json.loads(store.file(m, "teacher.json").read_text())
    assert info["learner"] == "ppo" and info["ppo"]["hidden"] == 32 and "state_dim" not in info
    curve = json.loads(store.file(m, "curve.json").read_text())
    assert [p["iteration"] for p in curve] == [0, 2, 4]
    assert [p["env_steps"] for p in curve] == [0, 400, 800]
    assert m.metrics["env_steps"] == 4 * 200 and m.metrics["iterations"] == 4
    log = open_log(store.file(m, "events.mcap"))
    episodes = [e for _, e in log.iter(topics="/episode")]
    assert log.counts["/eval"] == 3 and len(episodes) == m.metrics["episodes"] > 0
    assert [e["episode"] for e in episodes] == list(range(len(episodes)))
    assert all(e["epsilon"] is None and "kl_coeff" in e["extra"] for e in episodes)
    assert all(e["terminated"] == (e["length"] < 500) for e in episodes)  # win/death vs the cap
    assert curve[-1]["episode"] == len(episodes)
    teacher = load_teacher(store, "pac-teacher")
    assert isinstance(teacher.learner, PPOLearner) and not teacher.learner.recurrent


def _crash_with_a_checkpoint(root: Path) -> ArtifactStore:
    """A store in ``root`` whose PPO teacher build was interrupted after its iteration-2
    checkpoint (games in progress saved in ``env-state.npz``)."""
    other = ArtifactStore(root)

    def crash_at_3(progress) -> None:
        if progress.episode == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_teacher(TEACHER, other, checkpoint_every=2, progress=crash_at_3)
    (scratch,) = (root / ".scratch").iterdir()
    assert (scratch / "env-state.npz").is_file()
    return other


def test_ppo_teacher_is_deterministic_and_resumes_exactly(store, tmp_path) -> None:
    reference = store.resolve("pac-teacher")
    other = _crash_with_a_checkpoint(tmp_path / "a")
    assert other.list() == []  # nothing half-written
    seen: list[int] = []
    resumed = train_teacher(
        TEACHER, other, resume=True, checkpoint_every=2, progress=lambda p: seen.append(p.episode)
    )
    assert seen[0] == 3  # continued after the iteration-2 checkpoint
    assert resumed.id == reference.id and hashes(resumed) == hashes(reference)


@pytest.mark.parametrize("damage", ["planted-pickle", "truncated", "other-shape"])
def test_a_damaged_or_planted_scratch_is_never_unpickled_and_restarts_clean(
    store, tmp_path, damage, caplog
) -> None:
    """The games in progress are saved as plain arrays; a planted pickle is never loaded, and a
    scratch that cannot be resumed restarts the build from the start, with the same result."""
    import logging
    import pickle

    reference = store.resolve("pac-teacher")
    other = _crash_with_a_checkpoint(tmp_path / "a")
    (scratch,) = (tmp_path / "a" / ".scratch").iterdir()
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (Path.write_text, (marker, "x"))

    state = scratch / "env-state.npz"
    if damage == "planted-pickle":  # what the older scratch format held, and an .npz of objects
        (scratch / "env-state.pkl").write_bytes(pickle.dumps(Evil()))
        np.savez(state, obs=np.array([Evil()], dtype=object))
    elif damage == "truncated":
        state.write_bytes(state.read_bytes()[:100])
    else:
        with np.load(state) as data:
            arrays = {k: data[k] for k in data.files}
        arrays["vec.pac"] = arrays["vec.pac"][:1]
        np.savez(state, **arrays)
    with caplog.at_level(logging.WARNING, logger="eaa_cli.stages.train_teacher"):
        resumed = train_teacher(TEACHER, other, resume=True, checkpoint_every=2)
    assert "is damaged" in caplog.text and "starting over" in caplog.text
    assert not marker.exists()
    assert resumed.id == reference.id and hashes(resumed) == hashes(reference)


def test_the_tree_reads_the_observation_only_and_legacy_is_refused(store) -> None:
    tree = load_tree(store, "pac-tree")
    assert tree.policy.input_mode == "obs" and tree.policy.n_features == 13
    assert tree.policy.feature_names[0] == "wall N"
    m = store.resolve("pac-tree")
    assert 0.0 <= m.metrics["fidelity"] <= 1.0 and m.metrics["nodes_pacman"] >= 1
    with pytest.raises(ConfigError, match="legacy distillation .* needs a COMA teacher"):
        distill(DistillConfig(iterations=1, legacy=True), "pac-teacher", store)


@pytest.mark.parametrize("method", ["eaa", "aa", "none"])
def test_advised_ppo_student_runs_with_pacman_defaults(store, method: str) -> None:
    m = advise(
        AdviseConfig(heuristic="alternative", method=method, **SMALL_RUN),
        "pac-teacher",
        "pac-tree" if method != "none" else None,
        store,
    )
    settings = m.config["settings"]
    assert settings["family"] == "pacman" and settings["budget"] == 10
    assert m.config["alternative_every"] == 5 and "coma" not in m.config
    s = summarize(store.file(m, "events.mcap"))
    assert s["n_episodes"] == 12
    assert s["counts"].get("/advice", 0) == m.metrics["n_advice"]
    assert s["counts"].get("/reuse", 0) == m.metrics["n_reuse"]
    if method == "none":
        assert m.metrics["n_advice"] == 0 and m.metrics["budget"] == 0
    else:
        # every 5th call is advised until the 10 units are spent
        assert m.metrics["n_advice"] == 10 - m.metrics["budget_left"] > 0
    log = open_log(store.file(m, "events.mcap"))
    episodes = [e for _, e in log.iter(topics="/episode")]
    updates = sum(e["extra"].get("n_updates_in_episode", 0.0) for e in episodes)
    assert updates == m.metrics["env_steps"] // 300  # one PPO update per full buffer
    info = json.loads(store.file(m, "student.json").read_text())
    assert info["learner"] == "ppo" and info["ppo"]["train_batch_size"] == 300
    run = load_run(store, m.id)
    assert isinstance(run.student.learner, PPOLearner)
    # every evaluation window with an update says how own and advised rows entered it
    learning = [p["learning"] for p in json.loads(store.file(m, "curves.json").read_text())[
        "points"] if "learning" in p]  # fmt: skip
    assert learning and all(set(entry) <= {"own", "advice", "reuse"} for entry in learning)
    rows = sum(entry[src]["rows"] for entry in learning for src in entry)
    assert rows == updates * 300  # each update trains on one full buffer
    guided = sum(e.get("advice", {}).get("rows", 0) for e in learning)
    assert guided <= m.metrics["n_advice"]


def test_same_seed_same_run_bytes(store, tmp_path) -> None:
    config = AdviseConfig(heuristic="mistake", method="eaa", seed=4, **SMALL_RUN)
    first = advise(config, "pac-teacher", "pac-tree", store)
    again = advise(config, "pac-teacher", "pac-tree", store, force=True)
    assert again.id == first.id
    assert hashes(again)["curves.json"] == hashes(first)["curves.json"]
    assert hashes(again)["student.pt"] == hashes(first)["student.pt"]


def test_batched_eval_equals_sequential_eval(store) -> None:
    """run_eval_games plays the same episodes as run_eval_episode per seed (deployed and not)."""
    teacher = load_teacher(store, "pac-teacher")
    tree = load_tree(store, "pac-tree")
    env = make("pacman-classic")
    student = Student(
        learner=teacher.learner,
        agents=("pacman",),
        method=METHODS.get("eaa"),
        n_features=13,
        n_actions=4,
        input_mode="obs",
    )
    # give the internal model a few of the tree's paths, from states of a real game
    obs, _ = env.reset_arrays(5)
    for _ in range(30):
        path = tree.policy.trees[0].explain_one(obs[0])
        student.models[0].add(path, path.leaf_action)
        obs, _, _, terminated, truncated, _ = env.step_arrays(np.array([path.leaf_action]))
        if terminated or truncated:
            break
    seeds = [child_seed(9, "eval", k) for k in range(5)]
    for deployed in (False, True):
        batched = run_eval_games(make_vec("pacman-classic", 5), student, seeds, deployed=deployed)
        sequential = [
            (r.episode_return, r.length)
            for r in (run_eval_episode(env, student, seed=s, deployed=deployed) for s in seeds)
        ]
        assert batched == sequential


def test_online_rollout_records_executed_or_sampled_actions() -> None:
    def play(train_on: str) -> np.ndarray:
        cfg = PPOConfig(
            n_envs=1,
            rollout_fragment_length=4,
            train_batch_size=4,
            sgd_minibatch_size=4,
            num_sgd_iter=1,
            hidden=8,
            train_on=train_on,
        )
        learner = PPOLearner(13, 4, cfg, seed=0)
        rec = learner.online_recorder(500)
        obs = np.zeros((1, 13), np.float32)
        recorded = []
        for t in range(3):
            logits = learner.step_logits(obs)
            proposal = np.array([t % 4])
            rec.step(np.array([3]), 1.0, obs, None, None, proposal=proposal, terminated=False,
                     truncated=False)  # fmt: skip
            recorded.append(int(rec.buffer.actions[t, 0]))
            assert rec.buffer.logp[t, 0] == pytest.approx(
                float(logits[0, recorded[-1]] - np.log(np.exp(logits[0]).sum())), abs=1e-5
            )
        return np.array(recorded)

    assert play("executed").tolist() == [3, 3, 3]
    assert play("sampled").tolist() == [0, 1, 2]


def test_advised_students_train_on_executed_actions_with_the_advisors_probability() -> None:
    from eaa_cli.stages.train_ltt import LttConfig

    assert AdviseConfig().ppo.train_on == "executed-behaviour"
    assert LttConfig().ppo.train_on == "executed-behaviour"
    assert TrainTeacherConfig(env="pacman-classic").ppo.train_on == "executed"
    learner = PPOLearner(13, 4, AdviseConfig().ppo, seed=0)
    rec = learner.online_recorder(500)
    obs = np.zeros((1, 13), np.float32)
    for proposal in (3, 1):  # its own sample, then an advised 3
        logits = learner.step_logits(obs)
        rec.step(np.array([3]), 1.0, obs, None, None, proposal=np.array([proposal]),
                 terminated=False, truncated=False)  # fmt: skip
    own = float(logits[0, 3] - np.log(np.exp(logits[0]).sum()))
    assert rec.buffer.actions[:2, 0].tolist() == [3, 3]
    assert rec.buffer.logp[:2, 0].tolist() == pytest.approx([own, 0.0], abs=1e-5)


def test_feed_forward_teacher_skips_steps_once_its_budget_is_spent(store) -> None:
    teacher = Teacher(
        network=load_teacher(store, "pac-teacher").learner,
        tree=None,
        heuristic=make_heuristic("early", HeuristicConfig(), n_agents=1),
        budget=1,
        explain=False,
    )
    obs, masks = make("pacman-classic").reset_arrays(0)
    actions, imp = teacher.observe(obs, masks, None)
    assert actions is not None and imp is not None
    assert teacher.advise(0, student_action=0, tree_input=None, training=True) is not None
    assert teacher.budget == 0
    assert teacher.observe(obs, masks, None) == (None, None)
    assert teacher.advise(0, student_action=0, tree_input=None, training=True) is None


def test_advise_train_on_flag_sets_the_students_buffer(store, cli) -> None:
    base = ["--store", str(store.root), "advise", "--teacher", "pac-teacher", "--tree", "pac-tree"]
    base += ["--episodes", "2", "--eval-every", "2", "--eval-episodes", "1", "--json"]
    ids = {}
    for mode in ("executed-behaviour", "executed"):
        result = cli(*base, "--train-on", mode, "--name", f"pac-train-on-{mode}")
        assert result.exit_code == 0, result.output
        run = store.resolve(f"pac-train-on-{mode}", kind="run")
        assert run.config["ppo"]["train_on"] == mode
        ids[mode] = run.id
    assert ids["executed"] != ids["executed-behaviour"]  # a different algorithm, a different id
    # the default is executed-behaviour: the same run, found again
    result = cli(*base)
    assert result.exit_code == 0 and ids["executed-behaviour"] in result.output
    bad = cli(*base, "--train-on", "advice")
    assert bad.exit_code != 0 and "'advice' is not one of" in bad.output


def test_bad_input_is_one_line_errors(store, cli) -> None:
    with pytest.raises(ConfigError, match=r"^an advised PPO student plays one game"):
        AdviseConfig(ppo=PPOConfig())
    result = cli("train-teacher", "--env", "pacman-classic", "--episodes", "5", store=store)
    assert result.exit_code != 0
    assert "--episodes does not apply to the ppo learner; pass --iterations instead" in (
        result.output
    )


def test_envs_render_shows_the_maze(cli) -> None:
    result = cli("envs", "render", "pacman-classic", "--seed", "1", "--steps", "2")
    assert result.exit_code == 0, result.output
    assert result.output.count("step 0/500") == 1 and "step 2/500" in result.output
    assert "P" in result.output and "G" in result.output
