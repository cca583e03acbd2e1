"""Teacher (budget, confidence filter) and the advised student's per-step logic (reuse/ask/act)."""

from __future__ import annotations

import numpy as np
import pytest

from eaa_cli.advising.evaluation import run_eval_episode
from eaa_cli.advising.heuristics import HeuristicConfig, make_heuristic
from eaa_cli.advising.student import (
    METHODS,
    Student,
    StudentConfig,
    run_training_episode,
)
from eaa_cli.advising.teacher import Teacher, explanation_reason
from eaa_cli.envs import make
from eaa_cli.errors import ConfigError, UnknownNameError
from eaa_cli.learners.coma import ComaConfig, ComaLearner
from eaa_cli.trees.paths import TreeArrays, TreePolicy

N_OBS, N_ACT = 16, 6
NAMES = [f"f{i}" for i in range(N_OBS)]
ACTIONS = ["up", "right", "down", "left", "triage", "dig"]


def _leaf_tree(probs: list[float], agent: str) -> TreeArrays:
    """A single-leaf tree: every state gets the same path (no conditions) and leaf ``probs``."""
    return TreeArrays(
        feature=[-2],
        threshold=[-2.0],
        children_left=[-1],
        children_right=[-1],
        value=[probs],
        n_node_samples=[10],
        classes=list(range(N_ACT)),
        feature_names=NAMES,
        action_names=ACTIONS,
        agent=agent,
    )


def _split_tree(agent: str) -> TreeArrays:
    """node 0: f13 (room 3 rubble seen) <= 0.5 ? leaf 1 (up, 0.9) : leaf 2 (right, 0.9)."""
    return TreeArrays(
        feature=[13, -2, -2],
        threshold=[0.5, -2.0, -2.0],
        children_left=[1, -1, -1],
        children_right=[2, -1, -1],
        value=[[0.5, 0.5, 0, 0, 0, 0], [0.9, 0.1, 0, 0, 0, 0], [0.1, 0.9, 0, 0, 0, 0]],
        n_node_samples=[10, 5, 5],
        classes=list(range(N_ACT)),
        feature_names=NAMES,
        action_names=ACTIONS,
        agent=agent,
    )


def _policy(probs: list[float] | None = None) -> TreePolicy:
    probs = probs or [0.9, 0.02, 0.02, 0.02, 0.02, 0.02]
    return TreePolicy(
        [_leaf_tree(probs, "medic"), _leaf_tree(probs, "engineer")], ["medic", "engineer"]
    )


def _learner(seed: int = 0) -> ComaLearner:
    return ComaLearner(ComaConfig(), obs_dim=N_OBS, state_dim=56, n_actions=N_ACT, seed=seed)


def _student(method: str = "eaa", config: StudentConfig | None = None) -> Student:
    return Student(
        learner=_learner(1),
        agents=("medic", "engineer"),
        method=METHODS.get(method),
        n_features=N_OBS,
        n_actions=N_ACT,
        input_mode="obs",
        config=config or StudentConfig(),
        tree_id="tree0",
    )


def _teacher(budget: int, heuristic: str = "early", *, explain: bool = True, **kw) -> Teacher:
    h = make_heuristic(heuristic, HeuristicConfig(**kw), n_agents=2)
    return Teacher(network=None, tree=_policy(), heuristic=h, budget=budget, explain=explain)


class _Log:
    def __init__(self) -> None:
        self.events: list[tuple[str, object, int]] = []

    def __call__(self, event: object, clock: int) -> None:
        self.events.append((type(event).__name__, event, clock))

    def of(self, kind: str) -> list:
        return [e for k, e, _ in self.events if k == kind]


# --- teacher ------------------------------------------------------------------------------------


def test_budget_counts_advised_agent_steps_reaches_exactly_zero_and_eval_is_free() -> None:
    teacher = _teacher(budget=3)
    obs, masks = np.zeros((2, N_OBS), np.float32), np.ones((2, N_ACT), np.int8)
    teacher.observe(obs, masks, obs, student_logits=np.zeros((2, N_ACT)))
    given = [
        teacher.advise(i % 2, student_action=1, tree_input=obs[i % 2], training=True)
        for i in range(5)
    ]
    assert [g is not None for g in given] == [True, True, True, False, False]
    assert [g.budget_left for g in given[:3]] == [2, 1, 0]
    assert teacher.budget == 0 and teacher.n_advised == 3
    free = _teacher(budget=2)
    free.observe(obs, masks, obs, student_logits=np.zeros((2, N_ACT)))
    assert free.advise(0, student_action=1, tree_input=obs[0], training=False) is not None
    assert free.budget == 2 and free.n_advised == 0
    with pytest.raises(ConfigError, match="'budget' must be an int >= 0; got -1."):
        _teacher(budget=-1)


def test_confidence_filter() -> None:
    x = np.zeros(N_OBS, np.float32)
    confident = _leaf_tree([0.9, 0.1, 0, 0, 0, 0], "medic").explain_one(x)
    assert explanation_reason(confident, tree_action=0, network_action=0) is None
    assert explanation_reason(confident, tree_action=0, network_action=None) is None
    assert explanation_reason(confident, tree_action=0, network_action=3) == "network_disagrees"
    assert explanation_reason(confident, tree_action=1, network_action=0) == "tree_disagrees"
    half = _leaf_tree([0.5, 0.5, 0, 0, 0, 0], "medic").explain_one(x)  # > 0.5 is required
    assert explanation_reason(half, tree_action=0, network_action=0) == "low_confidence"
    # through the teacher: the leaf's top action (up) is unavailable here -> action only
    teacher = _teacher(budget=5)
    masks = np.ones((2, N_ACT), np.int8)
    masks[0, 0] = 0
    obs = np.zeros((2, N_OBS), np.float32)
    actions, _ = teacher.observe(obs, masks, obs, student_logits=np.zeros((2, N_ACT)))
    medic = teacher.advise(0, student_action=1, tree_input=obs[0], training=True)
    engineer = teacher.advise(1, student_action=1, tree_input=obs[1], training=True)
    assert medic.action == int(actions[0]) != 0 and medic.explanation is None
    assert medic.no_explanation_reason == "tree_disagrees"
    assert engineer.action == 0 and engineer.explanation is not None
    assert engineer.no_explanation_reason is None


def test_methods_registry() -> None:
    assert sorted(METHODS.names()) == [
        "aa",
        "decay-reuse",
        "eaa",
        "ltt",
        "none",
        "qchange",
        "random",
        "reuse-budget",
    ]
    with pytest.raises(UnknownNameError, match="eaa"):
        METHODS.get("eea")


# --- student ------------------------------------------------------------------------------------


def _episode(student, teacher, episode_idx=0, seed=3, log=None):
    env = make("usar-4room")
    student.learner.begin_training_episode()
    return run_training_episode(
        env,
        student,
        teacher,
        episode_idx=episode_idx,
        seed=seed,
        rng=np.random.default_rng(episode_idx),
        heuristic="early",
        log=log,
    )


def test_eaa_stores_at_once_then_reuses_and_counts_match_the_events() -> None:
    student, teacher, log = _student(), _teacher(budget=1000), _Log()
    res = _episode(student, teacher, log=log)
    advice, reuse, expl = log.of("Advice"), log.of("Reuse"), log.of("ExplanationEvent")
    # step 0: both agents asked (empty model), explanation stored; later steps reuse 'up' where
    # it is available and ask again where it is not
    assert [(a.step, a.agent) for a in advice[:2]] == [(0, "medic"), (0, "engineer")]
    assert all(e.stored for e in expl) and len(expl) == sum(a.explanation_attached for a in advice)
    assert student.model_sizes == [1, 1]
    masks = res.batch.masks[: res.length]
    for r in reuse:
        i = ("medic", "engineer").index(r.agent)
        assert r.action == 0 and masks[r.step, i, 0] == 1 and r.explanation_ids == [0]
        assert res.batch.actions[r.step, i] == 0
    first_stored = {}
    for a in advice:
        if a.explanation_attached:
            first_stored.setdefault(a.agent, a.step)
    for a in advice:  # after an agent stored 'up', it asks only where 'up' is unavailable
        i = ("medic", "engineer").index(a.agent)
        if a.step > first_stored[a.agent]:
            assert masks[a.step, i, 0] == 0 and a.explanation_attached is False
    assert res.n_advice == len(advice) == 1000 - teacher.budget == sum(student.n_advice)
    assert res.n_reuse == len(reuse) == sum(student.n_reuse) > 0
    assert res.n_explanations == len(expl)
    assert all(clock == ev.step for _, ev, clock in log.events)


def test_a_stored_path_answers_a_state_never_advised() -> None:
    policy = TreePolicy([_split_tree("medic"), _split_tree("engineer")], ["medic", "engineer"])
    h = make_heuristic("early", HeuristicConfig(), n_agents=2)
    teacher = Teacher(network=None, tree=policy, heuristic=h, budget=1000)
    student = _student()
    _episode(student, teacher)
    model = student.models[0]
    assert model.n_nodes == 2  # the root and the leaf of the advised branch only
    advised_leaf = model.to_dict()["nodes"][1]["node_id"]
    other = np.zeros(N_OBS, np.float32)
    other[13] = 1.0 if advised_leaf == 1 else 0.0  # a state on the other side: undecided
    assert model.decide_one(other)[0] == -1
    same = np.full(N_OBS, 0.25, np.float32)
    same[13] = 0.0 if advised_leaf == 1 else 1.0  # never seen, same branch
    assert model.decide_one(same)[1] == advised_leaf


def test_reuse_decay_gamma_j() -> None:
    student = _student(config=StudentConfig(reuse_decay=0.0))
    teacher = _teacher(budget=10_000)
    first = _episode(student, teacher, episode_idx=0)
    assert first.n_reuse > 0  # γ^0 = 1
    log = _Log()
    second = _episode(student, teacher, episode_idx=1, log=log)  # γ^1 = 0: never reuse
    assert second.n_reuse == 0 and log.of("Reuse") == []
    assert second.n_advice == 2 * second.length  # early: every (agent, step) asked instead
    assert (
        student.reuse_probability(0) == 1.0
        and _student(config=StudentConfig(reuse_decay=0.5)).reuse_probability(3) == 0.125
    )


def test_reuse_decay_per_follow_multiplies_each_agents_probability_at_each_follow() -> None:
    # γ = 0 per follow: each agent follows its internal model exactly once (p = 1, then 0),
    # over all training episodes; the other steps go to the teacher
    student = _student(config=StudentConfig(reuse_decay=0.0, reuse_decay_per="follow"))
    teacher = _teacher(budget=10_000)
    log = _Log()
    for j in range(3):
        _episode(student, teacher, episode_idx=j, log=log)
    reuse = log.of("Reuse")
    assert sorted(r.agent for r in reuse) == ["engineer", "medic"]
    assert student.follow_p == [0.0, 0.0] and student.reuse_probability(2) == 1.0
    # γ = 0.5: p halves per follow of that agent, whatever the episode
    half = _student(config=StudentConfig(reuse_decay=0.5, reuse_decay_per="follow"))
    _episode(half, _teacher(budget=10_000))
    assert half.follow_p == [0.5 ** half.n_reuse[0], 0.5 ** half.n_reuse[1]]
    assert sum(half.n_reuse) > 2
    with pytest.raises(ConfigError, match="'reuse_decay_per' must be one of episode, follow"):
        StudentConfig(reuse_decay_per="step")


def test_aa_advises_without_explanations_or_memory() -> None:
    student, teacher, log = _student("aa"), _teacher(budget=7, explain=False), _Log()
    res = _episode(student, teacher, log=log)
    advice = log.of("Advice")
    assert len(advice) == 7 == res.n_advice and teacher.budget == 0
    assert all(not a.explanation_attached and a.no_explanation_reason is None for a in advice)
    assert log.of("ExplanationEvent") == [] and log.of("Reuse") == [] and student.models is None
    for a in advice:
        i = ("medic", "engineer").index(a.agent)
        assert res.batch.actions[a.step, i] == a.teacher_action == a.executed_action


def test_none_method_is_the_own_policy() -> None:
    student = _student("none")
    res = _episode(student, None)
    assert res.n_advice == res.n_reuse == 0


def test_the_teacher_network_sees_every_step_with_the_executed_actions() -> None:
    network = _learner(5)
    seen: list[np.ndarray] = []
    recorded: list[np.ndarray] = []
    step_logits, record = network.step_logits, network.record_actions
    network.step_logits = lambda obs: (seen.append(obs.copy()), step_logits(obs))[1]
    network.record_actions = lambda a: (recorded.append(np.array(a)), record(a))[1]
    h = make_heuristic("alternative", HeuristicConfig(), n_agents=2)
    teacher = Teacher(network=network, tree=_policy(), heuristic=h, budget=100)
    res = _episode(_student(), teacher)
    assert len(seen) == len(recorded) == res.length
    np.testing.assert_array_equal(np.array(seen), res.batch.obs[: res.length])
    np.testing.assert_array_equal(np.array(recorded), res.batch.actions)


class _CountingNet:
    """A feed-forward network with fixed logits that counts its forward passes."""

    recurrent = False
    n_agents, obs_dim, n_actions = 2, N_OBS, N_ACT

    def __init__(self, logits: np.ndarray) -> None:
        self.logits, self.calls = logits, 0

    def start_episode(self) -> None:
        pass

    def step_logits(self, obs: np.ndarray) -> np.ndarray:
        self.calls += 1
        return self.logits.copy()

    def record_actions(self, actions: np.ndarray) -> None:
        pass


def test_see_defers_the_teachers_decision_to_advise_and_gives_observes_advice() -> None:
    rng = np.random.default_rng(0)
    obs = rng.random((2, N_OBS)).astype(np.float32)
    masks = np.ones((2, N_ACT), np.int8)
    masks[1, 2] = 0
    logits = rng.standard_normal((2, N_ACT)).astype(np.float32)
    advice = []
    for lazy in (False, True):
        net = _CountingNet(logits)
        h = make_heuristic("mistake", HeuristicConfig(threshold=0.0), n_agents=2)
        teacher = Teacher(network=net, tree=_policy(), heuristic=h, budget=10)
        if lazy:
            assert teacher.see(obs, masks, obs, student_logits=logits) is True
            assert net.calls == 0  # a feed-forward teacher waits until it is asked
        else:
            teacher.observe(obs, masks, obs, student_logits=logits)
        got = [
            teacher.advise(i, student_action=5, tree_input=obs[i], training=True) for i in range(2)
        ]
        assert net.calls == 1  # once per step, however many agents ask
        advice.append(got)
    assert advice[0] == advice[1] and all(a is not None for a in advice[0])
    # an ε-sampling teacher draws at see() time, so the rng stream is observe()'s
    draws = []
    for lazy in (False, True):
        teacher = Teacher(network=_CountingNet(logits), tree=_policy(), heuristic=h, budget=10)
        step_rng = np.random.default_rng(7)
        call = teacher.see if lazy else teacher.observe
        call(obs, masks, obs, student_logits=logits, epsilon=0.9, rng=step_rng)
        draws.append(
            (
                step_rng.random(),
                teacher.advise(0, student_action=5, tree_input=obs[0], training=True),
            )
        )
    assert draws[0] == draws[1]
    # a spent budget: a feed-forward teacher skips the step altogether
    spent = Teacher(network=_CountingNet(logits), tree=_policy(), heuristic=h, budget=0)
    assert spent.see(obs, masks, obs, student_logits=logits) is False
    assert spent.advise(0, student_action=5, tree_input=obs[0], training=True) is None


def test_evaluation_uses_no_teacher_and_no_budget() -> None:
    student, teacher = _student(), _teacher(budget=1000)
    _episode(student, teacher)
    budget, calls = teacher.budget, list(teacher.heuristic.__dict__.items())
    env = make("usar-4room")
    deployed = run_eval_episode(env, student, seed=11, deployed=True)
    policy = run_eval_episode(env, student, seed=11, deployed=False)
    assert teacher.budget == budget and list(teacher.heuristic.__dict__.items()) == calls
    assert deployed.batch is None and policy.batch is None
    # the policy-only episode is the greedy learner itself (same start as coma.evaluate's)
    from eaa_cli.learners.coma import evaluate
    from eaa_cli.seeding import child_seed

    alone = run_eval_episode(env, student, seed=child_seed(0, "coma-eval", 0), deployed=False)
    assert alone.episode_return == evaluate(env, student.learner, n_episodes=1, seed=0)[0]
    # legacy protocol: free advice (budget unchanged), alternative counter advances
    alt = _teacher(budget=50, heuristic="alternative")
    before = list(alt.heuristic.calls)
    run_eval_episode(
        env, _student("aa"), seed=11, deployed=True, teacher=alt, rng=np.random.default_rng(0)
    )
    assert alt.budget == 50 and alt.heuristic.calls != before


def test_legacy_ask_only_before_first_tree() -> None:
    student = _student(config=StudentConfig(legacy_ask_only_before_first_tree=True))
    teacher = _teacher(budget=1000)
    res = _episode(student, teacher)
    # the medic's explanation at step 0 builds the (team's) model: nobody is asked again
    assert res.n_advice == 1


def test_legacy_rebuild_keeps_pairs_until_the_rebuild_and_drops_the_exhausting_episode() -> None:
    student = _student(config=StudentConfig(legacy_rebuild_every=2))
    teacher = _teacher(budget=1000)
    _episode(student, teacher, episode_idx=0)
    student.end_training_episode(0, teacher.budget)
    assert student.model_sizes == [0, 0] and not student.model_built
    _episode(student, teacher, episode_idx=1)
    student.end_training_episode(1, teacher.budget)
    assert student.model_sizes == [1, 1] and student.model_built
    dropped = _student(config=StudentConfig(legacy_rebuild_every=1))
    _episode(dropped, _teacher(budget=3), episode_idx=0)
    dropped.end_training_episode(0, 0)  # the budget ran out in this episode: its pairs are lost
    assert dropped.model_sizes == [0, 0]


def test_per_agent_budgets_are_spent_separately() -> None:
    h = make_heuristic("early", HeuristicConfig(), n_agents=2)
    teacher = Teacher(
        network=None, tree=_policy(), heuristic=h, budget=2, budget_per_agent=True, n_agents=2
    )
    assert teacher.budget == 4 and teacher.budget_of(0) == teacher.budget_of(1) == 2
    obs = np.zeros((2, N_OBS), np.float32)
    masks = np.ones((2, N_ACT), np.int8)
    given = []
    for _ in range(3):
        teacher.observe(obs, masks, obs, student_logits=np.zeros((2, N_ACT), np.float32))
        given.append(teacher.advise(0, student_action=1, tree_input=obs[0], training=True))
    assert [a is not None for a in given] == [True, True, False]  # the medic's own 2
    assert [a.budget_left for a in given[:2]] == [1, 0]
    assert teacher.budget_of(0) == 0 and teacher.budget_of(1) == 2 and teacher.budget == 2
    shared = _teacher(budget=2)
    assert shared.budget_of(0) == shared.budget_of(1) == shared.budget == 2


class _OneLegalMedic:
    """USAR 4-room whose medic may only go 'up' (a stand-in for HFO's MOVE-only steps)."""

    def __init__(self) -> None:
        self.env = make("usar-4room")
        self.config = self.env.config

    def _fix(self, masks):
        masks = masks.copy()
        masks[0] = 0
        masks[0, 0] = 1
        return masks

    def reset_arrays(self, seed):
        obs, masks = self.env.reset_arrays(seed)
        return obs, self._fix(masks)

    def step_arrays(self, actions):
        obs, masks, *rest = self.env.step_arrays(actions)
        return (obs, self._fix(masks), *rest)

    def state(self):
        return self.env.state()


def test_an_agent_with_one_legal_action_is_neither_advised_nor_reusing() -> None:
    student, teacher, log = _student(), _teacher(budget=1000), _Log()
    res = run_training_episode(
        _OneLegalMedic(),
        student,
        teacher,
        episode_idx=0,
        seed=3,
        rng=np.random.default_rng(0),
        heuristic="early",
        log=log,
    )
    assert {a.agent for a in log.of("Advice")} == {"engineer"}
    assert all(r.agent == "engineer" for r in log.of("Reuse"))
    assert (res.batch.actions[: res.length, 0] == 0).all()  # the medic took its only action


def test_method_properties_say_what_each_method_reads() -> None:
    by = {
        name: (m.uses_teacher, m.uses_tree, m.takes_tree, m.learned_teacher)
        for name, m in METHODS.items()
    }
    assert by == {
        "eaa": (True, True, True, False),
        "aa": (True, False, True, False),
        "none": (False, False, False, False),
        "qchange": (True, False, False, False),
        "decay-reuse": (True, False, False, False),
        "reuse-budget": (True, False, False, False),
        "random": (False, False, False, False),
        "ltt": (True, False, False, True),
    }
