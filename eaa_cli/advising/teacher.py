"""The advising teacher: a trained network and/or its distilled tree, a heuristic and a budget.

Paper Alg. 1 and DESIGN.md §5.1-5.2; the original's ``teacher.py`` (spec/usar_original.md §3).
Each step the teacher *observes* the joint observation (its recurrent network must see every step
of every episode, fed the EXECUTED actions, so its actions and I(s) are right), which gives the
teacher's action and the state importance per agent. When the student consults it for one agent,
:meth:`Teacher.advise` spends one unit of budget if the heuristic fires, and attaches the tree's
explanation only when it is confident:

- the leaf's top probability is > 0.5 (``low_confidence`` otherwise),
- the leaf's top action is the tree policy's action here, i.e. it is available (``tree_disagrees``),
- it equals the network's action when a network advises (``network_disagrees``).

Otherwise the advice is the action only. Two modes: ``network`` (the network picks the action,
I(s) from its logits; the original's ``1-dt+nn``) and ``tree`` (tree-only: the tree picks the
action, I(s) from the student's own logits; the original's ``3-dt``). A heuristic with
``uses_context`` (the learned Learn to Teach policy, :mod:`eaa_cli.advising.ltt`) is asked through
``fires_in_context`` and also sees the student's logit range and the budget left.

Reads and writes nothing (the stage loads the teacher and the tree).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from eaa_cli.advising.heuristics import Heuristic
from eaa_cli.errors import ConfigError
from eaa_cli.learners.policy import StepPolicy, greedy_actions, importance, sample_actions
from eaa_cli.trees.paths import Explanation, TreePolicy, masked_greedy

__all__ = ["TeacherAdvice", "Teacher", "explanation_reason", "CONFIDENCE_MIN"]

logger = logging.getLogger(__name__)

CONFIDENCE_MIN = 0.5
"""An explanation needs a leaf top probability strictly above this (spec §5.1 step 6)."""


def explanation_reason(
    explanation: Explanation, tree_action: int, network_action: int | None
) -> str | None:
    """Why ``explanation`` must not be attached, or None if it may (DESIGN §5.2).

    Parameters
    ----------
    explanation : the tree's path of the advised state
    tree_action : the tree policy's action there (top leaf action among the available ones)
    network_action : the teacher network's action, None in tree-only mode
    """
    if not explanation.confidence > CONFIDENCE_MIN:
        return "low_confidence"
    if explanation.leaf_action != tree_action:
        return "tree_disagrees"
    if network_action is not None and explanation.leaf_action != network_action:
        return "network_disagrees"
    return None


@dataclass(frozen=True)
class TeacherAdvice:
    """One piece of advice for one agent at one step."""

    agent_idx: int
    action: int
    """the advised action (the network's, or the tree's in tree-only mode)"""
    importance: float
    """I(s) the heuristic saw"""
    explanation: Explanation | None
    """the attached decision path, None when not confident (or not explaining)"""
    no_explanation_reason: str | None
    """``low_confidence`` / ``tree_disagrees`` / ``network_disagrees``; None if attached or if the
    teacher does not explain (plain action advising)"""
    budget_left: int
    """budget after this advice"""


class Teacher:
    """Advises under a heuristic and a budget; see the module docstring.

    Parameters
    ----------
    network : the trained teacher network (None = tree-only mode)
    tree : the distilled per-agent trees (needed for tree-only mode and for explanations)
    heuristic : decides when to advise
    budget : advised (agent, step) pairs allowed in training; never goes below 0
    explain : attach explanations (EAA); False = plain action advising (AA)
    budget_per_agent : give every agent its own ``budget`` (the original HFO: one teacher process
        per agent; needs ``n_agents``) instead of one pool shared by all agents
    n_agents : number of agents (for ``budget_per_agent``)
    """

    def __init__(
        self,
        *,
        network: StepPolicy | None,
        tree: TreePolicy | None,
        heuristic: Heuristic,
        budget: int,
        explain: bool = True,
        budget_per_agent: bool = False,
        n_agents: int = 1,
    ) -> None:
        if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or budget < 0:
            raise ConfigError(f"'budget' must be an int >= 0; got {budget!r}.")
        if network is None and tree is None:
            raise ConfigError("a teacher needs a network or a tree; got neither")
        if explain and tree is None:
            raise ConfigError("an explaining teacher needs a tree; pass tree=... or explain=False")
        self.network = network
        self.tree = tree
        self.heuristic = heuristic
        self._pools = [int(budget)] * (int(n_agents) if budget_per_agent else 1)
        self.budget_per_agent = bool(budget_per_agent)
        self.explain = explain
        self.n_advised = 0
        """advice given in training (budget spent)"""
        self._actions: NDArray[np.int64] | None = None
        self._importance: NDArray[np.float64] | None = None
        self._tree_actions: NDArray[np.int64] | None = None
        # a heuristic with ``uses_context`` (the learned LtT teacher, advising.ltt) also sees the
        # student's logit range and the budget left at each decision
        self._context = bool(getattr(heuristic, "uses_context", False))
        self._student_importance: NDArray[np.float64] | None = None
        self._logits: NDArray[np.float32] | None = None
        # the seen step (obs, masks, tree inputs, student logits) until _decide() uses it
        self._pending: tuple[Any, ...] | None = None

    @property
    def budget(self) -> int:
        """Budget left (summed over the agents' budgets with ``budget_per_agent``)."""
        return sum(self._pools)

    def budget_of(self, agent_idx: int) -> int:
        """Budget left for agent ``agent_idx`` (the shared pool unless ``budget_per_agent``)."""
        return self._pools[agent_idx if self.budget_per_agent else 0]

    @property
    def mode(self) -> str:
        """``"network"`` or ``"tree"`` (tree-only)."""
        return "network" if self.network is not None else "tree"

    def start_episode(self) -> None:
        """Reset the network's recurrent state (call at every episode start, training or eval)."""
        if self.network is not None:
            self.network.start_episode()

    def observe(
        self,
        obs: NDArray[np.float32],
        masks: NDArray[np.int8],
        tree_inputs: NDArray[np.float32] | None,
        *,
        student_logits: NDArray[np.float32] | None = None,
        epsilon: float | None = None,
        rng: np.random.Generator | None = None,
    ) -> tuple[NDArray[np.int64] | None, NDArray[np.float64] | None]:
        """See this step: the teacher's actions and I(s) per agent.

        Once the budget is spent, a feed-forward teacher (``network.recurrent`` False, or a
        tree-only teacher) skips the step and returns ``(None, None)``.

        Parameters
        ----------
        obs : (n_agents, obs_dim) observations
        masks : (n_agents, n_actions) availability
        tree_inputs : (n_agents, n_features) the tree's inputs for this step (None without a tree)
        student_logits : the student's logits, for I(s) in tree-only mode
        epsilon, rng : sample the network's action at ε instead of greedy (the original's ε-noisy
            teacher, spec §9.5; only with ``legacy_teacher_epsilon``)
        """
        if not self.see(
            obs, masks, tree_inputs, student_logits=student_logits, epsilon=epsilon, rng=rng
        ):
            return None, None
        return self._decide()

    def see(
        self,
        obs: NDArray[np.float32],
        masks: NDArray[np.int8],
        tree_inputs: NDArray[np.float32] | None,
        *,
        student_logits: NDArray[np.float32] | None = None,
        epsilon: float | None = None,
        rng: np.random.Generator | None = None,
    ) -> bool:
        """:meth:`observe` this step, deciding the teacher's actions only when :meth:`advise`
        first needs them (most steps of an advised run never ask). Returns False when the step is
        skipped (see :meth:`observe`).

        Advances what must advance at every step: a recurrent network's state, and the ε draw of
        an ε-sampling teacher (so the rng stream is :meth:`observe`'s). The advice is the same.
        """
        recurrent = self.network is not None and getattr(self.network, "recurrent", True)
        self._actions = self._importance = self._tree_actions = None
        self._student_importance = self._logits = None
        if self.budget <= 0 and not recurrent:
            # nothing left to advise and no recurrent state to keep up to date: skip the work
            self._pending = None
            return False
        if self.network is not None and (recurrent or epsilon is not None):
            self._logits = self.network.step_logits(obs)
            if epsilon is not None:
                assert rng is not None, "an ε-sampling teacher needs an rng"
                self._actions = sample_actions(self._logits, masks, epsilon, rng)
        self._pending = (obs, masks, tree_inputs, student_logits)
        return True

    def _decide(self) -> tuple[NDArray[np.int64] | None, NDArray[np.float64] | None]:
        """The seen step's actions and I(s), computed once."""
        if self._pending is None:
            return self._actions, self._importance
        obs, masks, x, student_logits = self._pending
        self._pending = None
        if self.tree is not None and x is not None:
            self._tree_actions = masked_greedy(self.tree.action_probs(x), masks)
        if self.network is not None:
            logits = self._logits if self._logits is not None else self.network.step_logits(obs)
            if self._actions is None:
                self._actions = greedy_actions(logits, masks)
            self._importance = importance(logits, masks)
        else:
            assert self._tree_actions is not None, "a tree-only teacher needs tree inputs"
            assert student_logits is not None, "tree-only mode takes I(s) from the student"
            self._actions = self._tree_actions
            self._importance = importance(student_logits, masks)
        if self._context:
            assert student_logits is not None, "a context heuristic needs the student's logits"
            self._student_importance = importance(student_logits, masks)
        return self._actions, self._importance

    def record(self, executed: NDArray[np.int64]) -> None:
        """The executed actions of this step (the network's next last-action input)."""
        if self.network is not None:
            self.network.record_actions(executed)

    def advise(
        self,
        agent_idx: int,
        *,
        student_action: int,
        tree_input: NDArray[np.float32] | None,
        training: bool,
    ) -> TeacherAdvice | None:
        """Advice for agent ``agent_idx`` at the observed step, or None (no budget / no fire).

        Budget is spent only when ``training``; evaluation advice (the legacy protocol) is free.
        """
        pool = agent_idx if self.budget_per_agent else 0
        if self._pools[pool] <= 0:
            return None
        self._decide()
        assert self._actions is not None and self._importance is not None, (
            "call observe() or see() before advise()"
        )
        action = int(self._actions[agent_idx])
        imp = float(self._importance[agent_idx])
        if self._context:
            assert self._student_importance is not None, "call observe() before advise()"
            fires = self.heuristic.fires_in_context(  # type: ignore[attr-defined]
                agent_idx,
                imp,
                action,
                int(student_action),
                student_importance=float(self._student_importance[agent_idx]),
                budget_left=self._pools[pool],
            )
        else:
            fires = self.heuristic.fires(agent_idx, imp, action, int(student_action))
        if not fires:
            return None
        if training:
            self._pools[pool] -= 1
            self.n_advised += 1
        explanation, reason = None, None
        if self.explain:
            assert (
                self.tree is not None and tree_input is not None and self._tree_actions is not None
            )
            path = self.tree.trees[agent_idx].explain_one(tree_input)
            reason = explanation_reason(
                path,
                int(self._tree_actions[agent_idx]),
                action if self.network is not None else None,
            )
            explanation = path if reason is None else None
        return TeacherAdvice(
            agent_idx=agent_idx,
            action=action,
            importance=imp,
            explanation=explanation,
            no_explanation_reason=reason,
            budget_left=self._pools[pool],
        )
