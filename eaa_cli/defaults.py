"""The per-env-family defaults: one row per family the stages tell apart, read by every stage.

``advise``, ``transfer`` and ``train-ltt`` resolve the options a user leaves unset (budget,
heuristic thresholds, episodes, reuse parameters, LtT iterations...) from the row of the target
env's family, and the CLI help quotes the same rows. The key of a row is the USAR layout
(``"4room"``, ``"14room"``), else the env family (``"pacman"``, ``"hfo"``): :func:`family_key`.
A key without a row (an env family added later) takes the 4-room row, under its own key.

============  ==========  ==================  =====  ========  ==================  ==========
family        budget      thresholds imp/mis  alt k  episodes  reuse p/N/δ         LtT J/E/H
============  ==========  ==================  =====  ========  ==================  ==========
4room         10,000      1.5 / 3             4      5,000     0.2 / 100 / 0.98    6/10/200
14room        30,000      2 / 2               4      16,000    0.2 / 100 / 0.98    3/40/250
pacman        10          0.4 / 0.3           5      10,000    0.9 / 20 / 0.97     6/10/200
hfo           300/agent   0.7 / 0.3           5      2,000     0.2 / 100 / 0.98    6/10/200
============  ==========  ==================  =====  ========  ==================  ==========

Sources: USAR spec/usar_original.md §3.4 (``experiment_parameter.py``) and §3.2 (LtT); Pac-Man
spec/pacman_hfo_original.md §1.8 (its ``advise.py`` and the paper's b = 10) and §1.9 (reuse,
``fixedAdvise.py``); HFO §2.8 (300 per agent). Pac-Man and HFO have no LtT numbers of their own,
and HFO no reuse numbers: they take the 4-room ones. Artefact ids hash the resolved numbers, so a
value changed here changes ids and curves.

Reads and writes nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = [
    "ReuseDefaults",
    "FamilyDefaults",
    "FAMILY_DEFAULTS",
    "ZHU_REUSE",
    "TRANSFER_EPISODES",
    "CONTINUE_DECAY",
    "family_key",
    "family_defaults",
    "defaults_for",
]


@dataclass(frozen=True, kw_only=True)
class ReuseDefaults:
    """The parameters of the memory-based reuse baselines (``advising.reuse.ReuseConfig``)."""

    ask_probability: float
    """p_ask: probability of asking the teacher on a memory miss"""
    reuse_budget: int
    """N_reuse: per-state reuse budget set at each ask (reuse-budget)"""
    decay_rate: float
    """δ: per-state reuse probability factor after each training reuse (decay-reuse)"""
    qchange_threshold: float = 0.001
    """θ_q of the Q-change rule (EAA USAR and Zhu ``b25705c``: 0.001)"""
    reuse_after_budget: bool | None = None
    """keep reusing once the ask budget is gone; None = the variant's behaviour"""


@dataclass(frozen=True, kw_only=True)
class FamilyDefaults:
    """The defaults of one env family (one row of the table in the module docstring)."""

    key: str
    """the row's key: a USAR layout ("4room", "14room") or an env family ("pacman", "hfo")"""
    label: str
    """the family's short name in help and docs: 4-room, 14-room (USAR), Pac-Man, HFO"""
    budget: int
    """advice budget: advised (agent, step) pairs of a training run (and of an LtT session)"""
    budget_per_agent: bool = False
    """the budget is per agent (the original HFO ran one teacher process per agent, spec
    pacman_hfo_original.md §2.8); False = one pool shared by all agents"""
    importance_threshold: float
    """threshold t of the importance heuristic (I(s) >= t)"""
    mistake_threshold: float
    """threshold t of the mistake-correcting heuristic"""
    alternative_every: int
    """period k of the alternative heuristic (advise on every k-th call of an agent)"""
    episodes: int
    """training episodes of an advised run (the paper's lengths; Pac-Man ≈ 750k steps)"""
    reuse: ReuseDefaults
    """parameters of the memory-based reuse baselines (variant ``eaa``)"""
    ltt_iterations: int
    """LtT: PGPE iterations J"""
    ltt_session_episodes: int
    """LtT: training episodes E between a session's checkpoints"""
    ltt_checkpoints: int
    """LtT: checkpoints H per session"""

    def threshold(self, heuristic: str) -> float | None:
        """The threshold of ``heuristic``; None for the heuristics without one."""
        return {"importance": self.importance_threshold, "mistake": self.mistake_threshold}.get(
            heuristic
        )


_USAR_REUSE = ReuseDefaults(ask_probability=0.2, reuse_budget=100, decay_rate=0.98)
# USAR no_explanation.py (spec/baselines.md §2.3); HFO has none of its own and takes these

USAR_4ROOM = FamilyDefaults(
    key="4room",
    label="4-room",
    budget=10000,
    importance_threshold=1.5,
    mistake_threshold=3.0,
    alternative_every=4,
    episodes=5000,
    reuse=_USAR_REUSE,
    ltt_iterations=6,
    ltt_session_episodes=10,
    ltt_checkpoints=200,
)
USAR_14ROOM = FamilyDefaults(
    key="14room",
    label="14-room",
    budget=30000,
    importance_threshold=2.0,
    mistake_threshold=2.0,
    alternative_every=4,
    episodes=16000,
    reuse=_USAR_REUSE,
    ltt_iterations=3,
    ltt_session_episodes=40,
    ltt_checkpoints=250,
)
PACMAN = FamilyDefaults(
    key="pacman",
    label="Pac-Man",
    budget=10,
    importance_threshold=0.4,
    mistake_threshold=0.3,
    alternative_every=5,
    episodes=10000,
    reuse=ReuseDefaults(
        ask_probability=0.9, reuse_budget=20, decay_rate=0.97, reuse_after_budget=False
    ),
    ltt_iterations=6,  # no LtT numbers of its own: the 4-room ones
    ltt_session_episodes=10,
    ltt_checkpoints=200,
)
HFO = FamilyDefaults(
    key="hfo",
    label="HFO",
    budget=300,
    budget_per_agent=True,
    importance_threshold=0.7,
    mistake_threshold=0.3,
    alternative_every=5,
    episodes=2000,
    reuse=_USAR_REUSE,
    ltt_iterations=6,  # no LtT numbers of its own: the 4-room ones
    ltt_session_episodes=10,
    ltt_checkpoints=200,
)

FAMILY_DEFAULTS: dict[str, FamilyDefaults] = {
    row.key: row for row in (USAR_4ROOM, USAR_14ROOM, PACMAN, HFO)
}
"""The table: one row per family key, in the order of the module docstring."""

ZHU_REUSE = ReuseDefaults(ask_probability=1.0, reuse_budget=3, decay_rate=0.65)
"""Zhu et al.'s own reuse parameters (``variant="zhu"``, whatever the family):
``TeachingMario.java`` at ``b25705c`` with the teaching strategy Early, i.e. always ask (spec
baselines.md §5.3)."""

TRANSFER_EPISODES = 30000
"""Target episodes of a transfer run (the paper's: 30,000, every family)."""

CONTINUE_DECAY = 0.9995
"""Reuse decay γ of transfer method ``continue`` (paper Alg. 1): the internal model is followed
with probability γ^j in target episode j (0.05 after 6,000 episodes), so the network takes over;
with γ = 1 a student without reflection follows its source tree for ever
(docs/learning-from-advice.md)."""


def family_key(env_id: str, env: Any | None = None) -> str:
    """The key of ``env_id``'s row: the USAR layout ("4room", "14room"), else the env family.

    ``env`` is the env already built (its ``config.layout`` counts, overrides included); None
    reads the layout the id registers.
    """
    from eaa_cli.envs import spec

    env_spec = spec(env_id)
    if env_spec.family != "usar":
        return env_spec.family
    if env is None:
        return str(env_spec.config_cls(**env_spec.kwargs).layout)
    return str(env.config.layout)


def family_defaults(key: str) -> FamilyDefaults:
    """The row of a family key; a key without a row takes the 4-room row."""
    return FAMILY_DEFAULTS.get(key, USAR_4ROOM)


def defaults_for(env_id: str, env: Any | None = None) -> FamilyDefaults:
    """The defaults of a registered env id (``env``: as in :func:`family_key`).

    Examples
    --------
    >>> defaults_for("usar-14room").budget
    30000
    >>> defaults_for("pacman-classic").threshold("mistake")
    0.3
    """
    return family_defaults(family_key(env_id, env))
