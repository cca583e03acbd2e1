"""The advised student: per step and per agent, reuse, ask or act (paper Alg. 1, DESIGN.md §5.1).

For agent i at step t of training episode j:

(a) if the internal model decides an action for this state (and it is available) and
    ``U < γ^j`` (γ = ``reuse_decay``), take it (a ``/reuse`` event);
(b) else if the teacher has budget and the heuristic fires, take the teacher's action; with EAA the
    confident explanation is stored in the internal model at once (``/advice``, ``/explanation``);
(c) else take the student's own sampled action.

An agent with a single legal action (HFO between its decision epochs) has nothing to decide: it
takes that action, and neither the internal model nor the teacher is consulted.

The learner is trained on the EXECUTED actions (advised, reused or its own; a PPO student can
record its sampled ones instead, the original Pacman code's behaviour), with who decided each one
(``sources``: :data:`OWN`, :data:`ADVICE`, :data:`REUSE`), so that the update can treat guided
steps apart (COMA's ``guided_imitation``, ``guided_advantage``); and the teacher network sees
every step with those executed actions. The learner records the episode through its
``online_recorder``: COMA keeps the episode for one update at its end (``EpisodeResult.batch``),
PPO fills its rollout buffer and updates whenever the buffer is full. Methods (:data:`METHODS`):
``eaa`` (with the internal model), ``aa`` (plain action advising: same heuristics and budget, no
explanation, no memory; spec §7.1), ``ltt`` (the same step as ``aa``, with the learned Learn to
Teach policy as the teacher's heuristic) and ``none`` (no teacher).

Evaluation (clean and greedy, or the original's protocol) is in
:mod:`eaa_cli.advising.evaluation`.

Reads and writes nothing; events go to the ``log`` callback the stage passes (None = no logging).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from eaa_cli.advising.reflection import Reflection, Rejection
from eaa_cli.advising.reuse import REUSE_RULES, ReuseMemory
from eaa_cli.advising.teacher import Teacher
from eaa_cli.errors import ConfigError, is_int
from eaa_cli.events import Advice, ExplanationEvent, Reject, Reuse
from eaa_cli.events import Condition as EventCondition
from eaa_cli.registry import Registry
from eaa_cli.trees.memory import UNDECIDED, InternalModel
from eaa_cli.trees.paths import Explanation as DecisionPath
from eaa_cli.trees.paths import tree_inputs

__all__ = [
    "Method",
    "METHODS",
    "OWN",
    "ADVICE",
    "REUSE",
    "StudentConfig",
    "Student",
    "EpisodeResult",
    "run_training_episode",
    "reflect_on_teacher",
]

logger = logging.getLogger(__name__)

EventLog = Callable[[Any, int], None]
"""``log(event, clock)``: where a run's events go. A ``log`` with a ``reuse`` method
(:class:`eaa_cli.events.WriterLog`) gets the ``/reuse`` events through it, as keywords, instead of
as event objects."""

OWN, ADVICE, REUSE = 0, 1, 2
"""Who decided an executed action (the ``sources`` a learner's recorder gets per step): the
student's own policy, fresh teacher advice, or reuse of what the student stored (its internal
model, or a memory baseline's advice memory); their names in a learner's statistics are
``learners.policy.SOURCES``."""


@dataclass(frozen=True)
class Method:
    """An advising method: whether a teacher advises and what the student keeps of it."""

    name: str
    uses_teacher: bool
    uses_memory: bool
    """keeps explanations in an internal model (EAA)"""
    reuse_rule: str | None = None
    """keeps advice in a memory keyed by the exact observation, reused by this rule of
    :data:`~eaa_cli.advising.reuse.REUSE_RULES` (the baselines of Zhu et al.); None = no memory"""
    random_actions: bool = False
    """acts uniformly at random among the available actions at every step (and learns from it)"""
    learned_teacher: bool = False
    """a learned policy decides when the teacher advises (Learn to Teach, ``advising.ltt``)"""

    @property
    def deploys_memory(self) -> bool:
        """True if the deployed student consults what it stored (internal model or memory)."""
        return self.uses_memory or self.reuse_rule is not None

    @property
    def uses_tree(self) -> bool:
        """True if the method needs the teacher's distilled tree: its decision paths are the
        explanations that fill the internal model (EAA)."""
        return self.uses_memory

    @property
    def takes_tree(self) -> bool:
        """True if a tree may be passed: it explains (EAA) or, with ``teacher_mode="tree"``,
        advises alone (EAA, AA); the baselines, ``none`` and ``random`` read none."""
        return (
            self.uses_teacher
            and self.reuse_rule is None
            and not self.random_actions
            and not self.learned_teacher
        )


METHODS: Registry[Method] = Registry("method")
"""``eaa`` (advice + explanations + internal model), ``aa`` (advice only), ``none`` (no
teacher), the memory-based reuse baselines ``qchange``, ``decay-reuse``, ``reuse-budget`` (advice
asked with a fixed probability and remembered per exact observation) and ``random`` (uniform
random actions) and ``ltt`` (Learn to Teach: advice only, when a learned teacher policy says
so; :mod:`eaa_cli.advising.ltt`)."""
METHODS.register("eaa", Method("eaa", uses_teacher=True, uses_memory=True))
METHODS.register("aa", Method("aa", uses_teacher=True, uses_memory=False))
METHODS.register("none", Method("none", uses_teacher=False, uses_memory=False))
for _rule in REUSE_RULES.names():
    METHODS.register(_rule, Method(_rule, uses_teacher=True, uses_memory=False, reuse_rule=_rule))
del _rule
METHODS.register(
    "random", Method("random", uses_teacher=False, uses_memory=False, random_actions=True)
)
# Learn to Teach: advice only, as aa; a learned policy (advising.ltt) decides when to advise
METHODS.register("ltt", Method("ltt", uses_teacher=True, uses_memory=False, learned_teacher=True))


@dataclass(frozen=True, kw_only=True)
class StudentConfig:
    """The per-step switches of the advised student (defaults = paper)."""

    reuse_decay: float = 1.0
    """reuse decay γ (paper Alg. 1): reuse with probability γ^j in training episode j; 1.0 = never
    decay (the original's decay_ratio)"""
    reuse_decay_per: Literal["episode", "follow"] = "episode"
    """what γ counts: "episode" = γ^j in training episode j (paper Alg. 1); "follow" = each agent
    reuses with probability p, starting at 1 and multiplied by γ after each of its training
    follows (the original HFO code's follow_dt_prob, γ = 0.997 there; spec/pacman_hfo_original.md
    §2.9)"""
    legacy_ask_only_before_first_tree: bool = False
    """consult the teacher only while no internal model was built (the shipped EAA.py, spec §5.7)"""
    legacy_rebuild_every: int | None = None
    """store explanations only at every N-th training episode, rebuilding from all kept ones, while
    budget remains (the original: 1000; spec §5.4); None = store each at once (paper)"""
    legacy_teacher_epsilon: bool = False
    """the teacher network samples at the student's ε instead of acting greedily (spec §9.5)"""

    def __post_init__(self) -> None:
        g = self.reuse_decay
        if isinstance(g, bool) or not isinstance(g, (int, float)) or not 0.0 <= g <= 1.0:
            raise ConfigError(f"'reuse_decay' must be a float in [0, 1]; got {g!r}.")
        if self.reuse_decay_per not in ("episode", "follow"):
            raise ConfigError(
                f"'reuse_decay_per' must be one of episode, follow; got {self.reuse_decay_per!r}."
            )
        n = self.legacy_rebuild_every
        if n is not None and (not is_int(n) or n < 1):
            raise ConfigError(f"'legacy_rebuild_every' must be None or an int >= 1; got {n!r}.")


@dataclass
class Student:
    """The student team: its COMA learner, one internal model per agent, and its counters.

    Parameters
    ----------
    learner : the student's learner (COMA or PPO; a :class:`~eaa_cli.learners.policy.StepPolicy`
        with an ``online_recorder``)
    agents : agent names, in env order
    method : ``eaa``, ``aa`` or ``none``
    n_features, n_actions, input_mode : what the teacher's trees read (``paths.tree_inputs``)
    config : the per-step switches
    tree_id : artefact id of the tree the explanations come from (for the events)
    reuse : the advice memory of a memory-based method (``method.reuse_rule``), else None
    reflection : reject advice that cannot apply in this env (transfer, DESIGN §5.6); None =
        accept all advice
    reflect_reuse : ``reflection`` also covers the internal model: a stored branch it rejects is
        not followed (the step goes on to the teacher, then the student's own policy); False =
        follow the internal model wherever it decides (the original)
    distrust_until : in training episodes with index below this, an internal-model branch that
        ``reflection`` rejects is replaced by a uniform random available action (EAA Explore;
        0 = never)
    """

    learner: Any
    agents: tuple[str, ...]
    method: Method
    n_features: int
    n_actions: int
    input_mode: str
    config: StudentConfig = field(default_factory=StudentConfig)
    tree_id: str = ""
    reflection: Reflection | None = None
    reflect_reuse: bool = False
    distrust_until: int = 0
    reuse: ReuseMemory | None = None

    def __post_init__(self) -> None:
        n = len(self.agents)
        self.models: list[InternalModel] | None = (
            [InternalModel(n_features=self.n_features, agent=a).fit([]) for a in self.agents]
            if self.method.uses_memory
            else None
        )
        self.model_built = False
        """True once an internal model exists (first stored explanation, or first legacy rebuild)"""
        self.n_advice = [0] * n
        self.n_explanations = [0] * n
        """explanations attached to training advice (received)"""
        self.n_reuse = [0] * n
        self.follow_p = [1.0] * n  # per-agent reuse probability (reuse_decay_per = "follow")
        self.n_reject = [0] * n
        """advice (or branches) rejected by reflection"""
        self._kept: list[list[tuple[DecisionPath, int]]] = [[] for _ in range(n)]  # legacy rebuild
        self._pending: list[list[tuple[DecisionPath, int]]] = [[] for _ in range(n)]

    @property
    def model_sizes(self) -> list[int]:
        """Internal model size (nodes) per agent; zeros without memory."""
        if self.models is None:
            return [0] * len(self.agents)
        return [m.n_nodes for m in self.models]

    def reuse_probability(self, episode_idx: int) -> float:
        """γ^j for training episode j (0-based); 1.0 when γ counts follows instead."""
        if self.config.reuse_decay_per == "follow":
            return 1.0
        return float(self.config.reuse_decay**episode_idx)

    def follow_probabilities(self, episode_idx: int) -> list[float]:
        """Per agent, the probability that the student follows its internal model where it decides,
        at training episode ``episode_idx``: γ^j, or each agent's decayed follow probability
        (``reuse_decay_per = "follow"``). An evaluation after j training episodes passes j, so the
        deployed student uses its internal model as its next training episode would."""
        if self.config.reuse_decay_per == "follow":
            return list(self.follow_p)
        return [self.reuse_probability(episode_idx)] * len(self.agents)

    def _store(self, agent_idx: int, explanation: DecisionPath, action: int) -> None:
        assert self.models is not None
        if self.config.legacy_rebuild_every is None:
            self.models[agent_idx].add(explanation, action)
            self.model_built = True
        else:
            self._pending[agent_idx].append((explanation, action))

    def end_training_episode(self, episode_idx: int, budget_left: int) -> None:
        """Legacy rebuild bookkeeping after training episode ``episode_idx`` (0-based).

        The original kept an episode's agreed pairs only if budget remained after it (so the
        episode that exhausts the budget loses its pairs) and rebuilt every N episodes while
        budget remained (spec §5.2, §5.4).
        """
        every = self.config.legacy_rebuild_every
        if every is None or self.models is None:
            return
        for i in range(len(self.agents)):
            if budget_left > 0:
                self._kept[i].extend(self._pending[i])
            self._pending[i] = []
        if (episode_idx + 1) % every == 0 and budget_left > 0:
            for i, model in enumerate(self.models):
                model.fit([e for e, _ in self._kept[i]], [a for _, a in self._kept[i]])
            self.model_built = True


@dataclass
class EpisodeResult:
    """One played episode."""

    batch: Any
    """the episode's training batch when the learner updates once per episode (COMA), else None
    (evaluation episodes, and PPO, which updates inside the episode)"""
    episode_return: float
    length: int
    terminated: bool
    n_advice: int = 0
    n_explanations: int = 0
    n_reuse: int = 0
    n_reject: int = 0
    stats: dict[str, float] = field(default_factory=dict)
    """learner statistics of updates done during the episode (PPO)"""


def run_training_episode(
    env: Any,
    student: Student,
    teacher: Teacher | None,
    *,
    episode_idx: int,
    seed: int,
    rng: np.random.Generator,
    heuristic: str = "",
    log: EventLog | None = None,
    clock: int = 0,
) -> EpisodeResult:
    """Play training episode ``episode_idx`` with advice; the caller then updates the learner.

    A COMA learner: call ``student.learner.begin_training_episode()`` first (it anneals ε), then
    update on ``result.batch``; a PPO learner updates itself. ``seed`` resets the env,
    ``rng`` draws the student's actions and the reuse coins. Events are logged at clock
    ``clock + t`` (t = step in the episode).
    """
    learner = student.learner
    limit = int(env.config.episode_limit)
    n = learner.n_agents
    agents = student.agents
    models = student.models
    cfg = student.config
    rec = learner.online_recorder(limit)
    epsilon = rec.epsilon
    reuse_p = student.reuse_probability(episode_idx)
    per_follow = cfg.reuse_decay_per == "follow"
    needs_x = models is not None or (teacher is not None and teacher.tree is not None)
    counts = [0, 0, 0, 0]  # advice, explanations, reuse, rejections
    reflection = student.reflection
    distrust = reflection is not None and (
        student.reflect_reuse or episode_idx < student.distrust_until
    )

    obs, masks = env.reset_arrays(seed)
    rec.start(obs, masks, env.state())
    learner.start_episode()
    if teacher is not None:
        teacher.start_episode()
    if student.reuse is not None:
        student.reuse.start_episode()
    prev = np.full(n, -1, dtype=np.int64)
    terminated, t = False, 0
    while t < limit:
        logits = learner.step_logits(obs)
        proposal = rec.propose(logits, masks, rng)
        x = (
            tree_inputs(obs, prev, t, n_actions=student.n_actions, mode=student.input_mode)
            if needs_x
            else None
        )
        if teacher is not None:
            teacher.see(
                obs,
                masks,
                x,
                student_logits=logits,
                epsilon=epsilon if cfg.legacy_teacher_epsilon else None,
                rng=rng,
            )
        executed = proposal.copy()
        sources = np.zeros(n, dtype=np.int8)  # OWN unless advice or reuse decides below
        single = (masks > 0).sum(axis=1) <= 1
        for i in range(n):
            if single[i]:  # one legal action (HFO between decision epochs): nothing to decide
                continue
            if student.method.random_actions:  # the "random action" reference
                avail = np.flatnonzero(masks[i])
                executed[i] = int(avail[rng.integers(avail.size)])
                continue
            if student.reuse is not None:  # memory-based reuse baselines: their own step
                _memory_step(
                    student,
                    teacher,
                    i,
                    obs[i],
                    masks[i],
                    logits[i],
                    int(proposal[i]),
                    executed,
                    sources,
                    counts,
                    rng,
                    log,
                    episode_idx,
                    t,
                    clock,
                    heuristic,
                )
                continue
            # --- (a) the internal model decides, and the reuse coin says yes
            if models is not None:
                assert x is not None  # needs_x
                action, leaf, eid = models[i].decide_one(x[i])
                if action != UNDECIDED and masks[i, action] > 0:
                    explore = distrust and episode_idx < student.distrust_until
                    rejection = (
                        reflection.check(i, obs[i], models[i].path_feature_names(eid))
                        if distrust and reflection is not None  # distrust needs a reflection
                        else None
                    )
                    if rejection is not None:
                        _reject(
                            student,
                            i,
                            rejection,
                            "internal_model",
                            counts,
                            log,
                            episode_idx,
                            t,
                            clock,
                        )
                        if explore:  # EAA Explore: act at random on this branch
                            avail = np.flatnonzero(masks[i])
                            executed[i] = int(avail[rng.integers(avail.size)])
                            continue
                        action = UNDECIDED  # the branch is not followed; go on to (b)
                if action != UNDECIDED and masks[i, action] > 0:
                    p = student.follow_p[i] if per_follow else reuse_p
                    if p >= 1.0 or rng.random() < p:
                        if per_follow:
                            student.follow_p[i] *= cfg.reuse_decay
                        _reuse(
                            student,
                            i,
                            action,
                            executed,
                            sources,
                            counts,
                            log,
                            episode_idx,
                            t,
                            clock,
                            leaf_id=leaf,
                            explanation_ids=[eid],
                        )
                        continue
            # --- (b) ask the teacher: budget left and the heuristic fires
            if teacher is None or teacher.budget_of(i) <= 0:
                continue
            if cfg.legacy_ask_only_before_first_tree and student.model_built:
                continue
            if reflection is not None:
                rejection = reflect_on_teacher(reflection, teacher, i, obs[i], x)
                if rejection is not None:  # not consulted: no budget, no heuristic call
                    _reject(student, i, rejection, "advice", counts, log, episode_idx, t, clock)
                    continue
            advice = teacher.advise(
                i,
                student_action=int(proposal[i]),
                tree_input=None if x is None else x[i],
                training=True,
            )
            if advice is None:
                continue
            executed[i] = advice.action
            sources[i] = ADVICE
            counts[0] += 1
            student.n_advice[i] += 1
            explanation = advice.explanation
            stored = explanation is not None and models is not None
            if explanation is not None:
                counts[1] += 1
                student.n_explanations[i] += 1
                if stored:
                    student._store(i, explanation, advice.action)
            if log is not None:
                log(
                    _advice_event(advice, agents[i], heuristic, int(proposal[i]), episode_idx, t),
                    clock + t,
                )
                if explanation is not None:
                    log(
                        ExplanationEvent(
                            episode=episode_idx,
                            step=t,
                            agent=agents[i],
                            tree_id=student.tree_id,
                            leaf_id=explanation.leaf_id,
                            conditions=[
                                EventCondition(**c.to_dict()) for c in explanation.conditions
                            ],
                            leaf_action=explanation.leaf_action,
                            leaf_action_name=explanation.leaf_action_name,
                            confidence=explanation.confidence,
                            stored=stored,
                        ),
                        clock + t,
                    )
            # (c) otherwise the student's own proposal stays in ``executed``
        learner.record_actions(executed)
        if teacher is not None:
            teacher.record(executed)
        obs, masks, reward, terminated, truncated, _ = env.step_arrays(executed)
        rec.step(
            executed,
            reward,
            obs,
            masks,
            env.state(),
            proposal=proposal,
            sources=sources,
            terminated=terminated,
            truncated=truncated,
        )
        prev = executed
        t += 1
        if terminated or truncated:
            break
    batch, stats = rec.finish(terminated=bool(terminated))
    return EpisodeResult(
        batch=batch,
        episode_return=float(rec.episode_return),
        length=t,
        terminated=bool(terminated),
        n_advice=counts[0],
        n_explanations=counts[1],
        n_reuse=counts[2],
        n_reject=counts[3],
        stats=stats,
    )


def _advice_event(
    advice: Any, agent: str, heuristic: str, student_action: int, episode_idx: int, t: int
) -> Advice:
    return Advice(
        episode=episode_idx,
        step=t,
        agent=agent,
        heuristic=heuristic,
        importance=advice.importance,
        teacher_action=advice.action,
        student_action=student_action,
        executed_action=advice.action,
        budget_left=advice.budget_left,
        explanation_attached=advice.explanation is not None,
        no_explanation_reason=advice.no_explanation_reason,
    )


def _memory_step(
    student: Student,
    teacher: Teacher | None,
    i: int,
    obs_row: NDArray[np.number[Any]],
    mask: NDArray[np.integer[Any]],
    logits: NDArray[np.floating[Any]],
    proposal: int,
    executed: NDArray[np.integer[Any]],
    sources: NDArray[np.integer[Any]],
    counts: list[int],
    rng: np.random.Generator,
    log: EventLog | None,
    episode_idx: int,
    t: int,
    clock: int,
    heuristic: str,
) -> None:
    """One agent's step under a memory-based reuse baseline (spec/baselines.md §2): reuse the
    remembered advice of this exact observation if the rule says so; else, with budget left and
    the ask coin, take the teacher's action and remember it; else keep the student's proposal."""
    memory = student.reuse
    assert memory is not None
    key = memory.key(obs_row)
    budget = teacher.budget_of(i) if teacher is not None else 0
    action = memory.decide(
        i, key, training=True, rng=rng, budget_left=budget, logits=logits, mask=mask
    )
    if action is not None:
        _reuse(
            student,
            i,
            int(action),
            executed,
            sources,
            counts,
            log,
            episode_idx,
            t,
            clock,
            leaf_id=-1,
            explanation_ids=[],
            memory_key=memory.key_repr(key),
        )
        return
    if teacher is None or budget <= 0 or not memory.wants_advice(i, key, rng=rng):
        return
    advice = teacher.advise(i, student_action=proposal, tree_input=None, training=True)
    assert advice is not None, "a memory-based method's teacher advises whenever asked"
    executed[i] = advice.action
    sources[i] = ADVICE
    memory.store(i, key, advice.action, logits=logits)
    counts[0] += 1
    student.n_advice[i] += 1
    if log is not None:
        log(
            _advice_event(advice, student.agents[i], heuristic, proposal, episode_idx, t), clock + t
        )


def _reuse(
    student: Student,
    i: int,
    action: int,
    executed: NDArray[np.integer[Any]],
    sources: NDArray[np.integer[Any]],
    counts: list[int],
    log: EventLog | None,
    episode_idx: int,
    t: int,
    clock: int,
    **where: Any,
) -> None:
    """Agent ``i`` executes a stored action: count it and log ``/reuse`` (``where`` = the event's
    leaf_id, explanation_ids and, for an advice memory, memory_key)."""
    executed[i] = action
    sources[i] = REUSE
    counts[2] += 1
    student.n_reuse[i] += 1
    if log is not None:
        fast = getattr(log, "reuse", None)  # events.WriterLog: the same bytes, no event object
        if fast is not None:
            fast(
                episode=episode_idx,
                step=t,
                agent=student.agents[i],
                action=action,
                clock=clock + t,
                **where,
            )
        else:
            log(
                Reuse(episode=episode_idx, step=t, agent=student.agents[i], action=action, **where),
                clock + t,
            )


def _reject(
    student: Student,
    i: int,
    rejection: Any,
    source: Literal["advice", "internal_model"],
    counts: list[int],
    log: EventLog | None,
    episode_idx: int,
    t: int,
    clock: int,
) -> None:
    counts[3] += 1
    student.n_reject[i] += 1
    if log is not None:
        fast = getattr(log, "reject", None)  # events.WriterLog: the same bytes, no event object
        if fast is not None:
            fast(
                episode=episode_idx,
                step=t,
                agent=student.agents[i],
                reason=rejection.reason,
                features=rejection.features,
                source=source,
                clock=clock + t,
            )
            return
        log(
            Reject(
                episode=episode_idx,
                step=t,
                agent=student.agents[i],
                reason=rejection.reason,
                features=list(rejection.features),
                source=source,
            ),
            clock + t,
        )


def reflect_on_teacher(
    reflection: Reflection,
    teacher: Teacher,
    agent_idx: int,
    obs_row: NDArray[np.float32],
    x: NDArray[np.float32] | None,
) -> Rejection | None:
    """Reflection's verdict on asking ``teacher`` for agent ``agent_idx`` here: the rejection, or
    None when the advice may be taken. The features tested are those of the path the teacher's
    tree would explain this state with (none without a tree)."""
    tested: tuple[str, ...] = ()
    if teacher.tree is not None and x is not None:
        tested = teacher.tree.trees[agent_idx].tested_feature_names(x[agent_idx])
    return reflection.check(agent_idx, obs_row, tested)
