"""Memory-based reuse rules: first visit, reuse, budgets, decay, Q-change, variants, errors."""

from __future__ import annotations

import numpy as np
import pytest

from eaa_cli.advising.reuse import (
    REUSE_RULES,
    ReuseConfig,
    ReuseMemory,
    default_reuse_config,
    key_repr,
    obs_key,
)
from eaa_cli.errors import ConfigError

OBS_A = np.array([0, 1, 1, 0], dtype=np.float32)
OBS_B = np.array([1, 0, 1, 0], dtype=np.float32)


class NoDraw:
    """An rng that fails the test if anything draws from it."""

    def random(self) -> float:
        raise AssertionError("unexpected draw")


class Fixed:
    """An rng returning preset uniforms, in order."""

    def __init__(self, *values: float) -> None:
        self.values = list(values)

    def random(self) -> float:
        return self.values.pop(0)


def logits_with(action: int, value: float, n_actions: int = 6) -> np.ndarray:
    z = np.zeros(n_actions, dtype=np.float32)
    z[action] = value
    return z


def memory(n_agents: int = 2, **kw: object) -> ReuseMemory:
    return ReuseMemory(ReuseConfig(**kw), n_agents=n_agents)  # type: ignore[arg-type]


# --- registry, keys, defaults


def test_registry_lists_the_three_rules_with_paper_labels() -> None:
    assert REUSE_RULES.names() == ["qchange", "decay-reuse", "reuse-budget"]
    assert REUSE_RULES.get("reuse-budget").label == "Reusing Budget"
    assert ReuseConfig(rule="decay-reuse").label == "Decay Reusing Probability"


def test_keys_are_exact_observations() -> None:
    assert obs_key(OBS_A) == obs_key(np.array([0, 1, 1, 0])) == b"i" + bytes([0, 1, 1, 0])
    assert obs_key(OBS_A) != obs_key(OBS_B)
    # non-integral values are not rounded into an integer key
    assert obs_key(np.array([0.5, 1.0])) != obs_key(np.array([0.0, 1.0]))
    assert ReuseMemory.key(OBS_A) == obs_key(OBS_A)
    r = key_repr(obs_key(OBS_A))
    assert len(r) == 12 and int(r, 16) >= 0 and r == ReuseMemory.key_repr(obs_key(OBS_A))
    assert r != key_repr(obs_key(OBS_B))


def test_default_configs_per_family_and_zhu() -> None:
    usar = default_reuse_config("4room", "reuse-budget")
    assert (usar.ask_probability, usar.reuse_budget, usar.decay_rate) == (0.2, 100, 0.98)
    assert usar.qchange_threshold == 0.001 and usar.reuses_after_budget
    pac = default_reuse_config("pacman", "decay-reuse")
    assert (pac.ask_probability, pac.reuse_budget, pac.decay_rate) == (0.9, 20, 0.97)
    assert not pac.reuses_after_budget
    zhu = default_reuse_config("14room", "qchange", variant="zhu")
    assert (zhu.ask_probability, zhu.reuse_budget, zhu.decay_rate) == (1.0, 3, 0.65)
    assert zhu.variant == "zhu" and not zhu.reuses_after_budget
    assert default_reuse_config("unknown", "qchange") == default_reuse_config("4room", "qchange")
    assert ReuseConfig() == ReuseConfig(rule="qchange", variant="eaa", ask_probability=0.2)


# --- reuse budget


def test_reuse_budget_first_visit_reuse_and_exhaustion_eaa() -> None:
    mem = memory(rule="reuse-budget", reuse_budget=3, ask_probability=1.0)
    k = obs_key(OBS_A)
    # first visit: a miss, and p_ask = 1 asks without drawing
    assert mem.decide(0, k, training=True, rng=NoDraw(), budget_left=10) is None
    assert mem.wants_advice(0, k, rng=NoDraw())
    mem.store(0, k, 4)
    assert mem.entry(0, k).reuse_left == 3
    got = [mem.decide(0, k, training=True, rng=NoDraw(), budget_left=10) for _ in range(4)]
    assert got == [4, 4, 4, None]
    assert mem.entry(0, k).reuse_left == 0
    # EAA: an exhausted state stays dead, it is never asked again
    assert not mem.wants_advice(0, k, rng=NoDraw())
    assert mem.n_reuse == [3, 0] and mem.n_stored == [1, 0] and mem.n_entries(0) == 1


def test_reuse_budget_evaluation_changes_nothing() -> None:
    mem = memory(rule="reuse-budget", reuse_budget=2)
    k = obs_key(OBS_A)
    mem.store(0, k, 1)
    for _ in range(5):
        assert mem.decide(0, k, training=False, rng=NoDraw(), budget_left=0) == 1
    assert mem.entry(0, k).reuse_left == 2
    assert mem.decide(0, k, training=True, rng=NoDraw(), budget_left=0) == 1  # eaa: after B = 0
    assert mem.entry(0, k).reuse_left == 1


def test_reuse_budget_zhu_falls_through_and_stops_with_the_budget() -> None:
    mem = memory(rule="reuse-budget", variant="zhu", reuse_budget=1, ask_probability=1.0)
    k = obs_key(OBS_A)
    mem.start_episode()
    mem.store(0, k, 2)
    assert mem.decide(0, k, training=True, rng=NoDraw(), budget_left=0) is None  # no budget
    assert mem.entry(0, k).reuse_left == 1
    assert mem.decide(0, k, training=True, rng=NoDraw(), budget_left=5) == 2
    assert mem.decide(0, k, training=True, rng=NoDraw(), budget_left=5) is None
    # asked already in this episode: no second ask
    assert not mem.wants_advice(0, k, rng=NoDraw())
    mem.start_episode()
    assert mem.wants_advice(0, k, rng=NoDraw())  # falls through to asking, in a new episode
    mem.store(0, k, 3)  # overwrites the action and resets n
    assert mem.entry(0, k).action == 3 and mem.entry(0, k).reuse_left == 1


def test_reuse_after_budget_override() -> None:
    mem = memory(rule="reuse-budget", reuse_after_budget=False)  # the EAA Pac-Man code
    k = obs_key(OBS_A)
    mem.store(0, k, 2)
    assert mem.decide(0, k, training=True, rng=NoDraw(), budget_left=0) is None
    assert mem.decide(0, k, training=True, rng=NoDraw(), budget_left=1) == 2


# --- decay reuse


def test_decay_reuse_probability_after_k_reuses() -> None:
    mem = memory(rule="decay-reuse", decay_rate=0.98)
    k = obs_key(OBS_A)
    mem.store(0, k, 5)
    # p = 1 at first: reuse without a draw, then p = 0.98
    assert mem.decide(0, k, training=True, rng=NoDraw(), budget_left=1) == 5
    assert mem.entry(0, k).reuse_probability == 0.98
    # U = 0.9 < 0.98: reuse, p = 0.98 * 0.98
    assert mem.decide(0, k, training=True, rng=Fixed(0.9), budget_left=1) == 5
    assert mem.entry(0, k).reuse_probability == 0.98 * 0.98
    # U = 0.97 >= 0.9604: no reuse, p unchanged; EAA never asks a state in memory
    assert mem.decide(0, k, training=True, rng=Fixed(0.97), budget_left=1) is None
    assert mem.entry(0, k).reuse_probability == 0.98 * 0.98
    assert not mem.wants_advice(0, k, rng=NoDraw())
    for _ in range(33):  # 35 reuses in all: p = 0.98^35 < 0.5 (0.98^34 > 0.5)
        assert mem.decide(0, k, training=True, rng=Fixed(0.0), budget_left=1) == 5
    p = mem.entry(0, k).reuse_probability
    assert p == pytest.approx(0.98**35, rel=1e-12) and p < 0.5 < 0.98**34
    # evaluation reuses by the coin and never decays p
    assert mem.decide(0, k, training=False, rng=Fixed(0.0), budget_left=1) == 5
    assert mem.decide(0, k, training=False, rng=Fixed(0.6), budget_left=1) is None
    assert mem.entry(0, k).reuse_probability == p
    assert mem.n_reuse[0] == 36


def test_decay_reuse_store_resets_probability_zhu() -> None:
    mem = memory(rule="decay-reuse", variant="zhu", decay_rate=0.5, ask_probability=1.0)
    k = obs_key(OBS_A)
    mem.store(0, k, 1)
    assert mem.decide(0, k, training=True, rng=NoDraw(), budget_left=3) == 1
    assert mem.decide(0, k, training=True, rng=Fixed(0.7), budget_left=3) is None  # 0.7 >= 0.5
    mem.start_episode()
    assert mem.wants_advice(0, k, rng=NoDraw())
    mem.store(0, k, 2)
    assert mem.entry(0, k).reuse_probability == 1.0 and mem.entry(0, k).action == 2


def test_decay_reuse_is_deterministic_with_a_seeded_generator() -> None:
    def run(seed: int) -> list[int | None]:
        mem = memory(rule="decay-reuse", decay_rate=0.8, ask_probability=0.5)
        rng = np.random.default_rng(seed)
        out: list[int | None] = []
        for t in range(60):
            o = np.array([t % 3, 1], dtype=np.float32)
            k = obs_key(o)
            a = mem.decide(0, k, training=True, rng=rng, budget_left=100)
            if a is None and mem.wants_advice(0, k, rng=rng):
                mem.store(0, k, t % 6)
                a = -(t % 6) - 1  # mark asks
            out.append(a)
        return out

    first = run(7)
    assert first == run(7)
    assert any(a is not None and a >= 0 for a in first)  # reuses happened
    assert any(a is not None and a < 0 for a in first)  # asks happened
    assert any(a is None for a in first)  # and failed coins
    assert run(7) != run(8)


# --- Q-change


def test_qchange_eaa_first_visit_records_and_reuse_keeps_on_increase() -> None:
    mem = memory(rule="qchange", qchange_threshold=0.001)
    k = obs_key(OBS_A)
    mem.store(0, k, 2, logits=logits_with(2, 1.0))  # first visit: q0 = 1.0, no comparison
    assert mem.entry(0, k).value_at_ask == 1.0
    # reuse with the logit up by 0.5: kept
    assert (
        mem.decide(0, k, training=True, rng=NoDraw(), budget_left=0, logits=logits_with(2, 1.5))
        == 2
    )
    assert mem.n_entries(0) == 1 and mem.n_deleted == [0, 0]
    # q0 is never updated: 1.25 is still an increase over 1.0
    assert (
        mem.decide(0, k, training=True, rng=NoDraw(), budget_left=0, logits=logits_with(2, 1.25))
        == 2
    )
    assert mem.entry(0, k).value_at_ask == 1.0
    # back at q0 (no increase, default θ_q = 0.001): deleted after this reuse
    z = logits_with(2, 1.0)
    assert mem.decide(0, k, training=True, rng=NoDraw(), budget_left=0, logits=z) == 2
    assert mem.n_entries(0) == 0 and mem.n_deleted == [1, 0]


def test_qchange_eaa_deletes_when_no_increase_then_asks_again() -> None:
    mem = memory(rule="qchange", qchange_threshold=0.25, ask_probability=1.0)
    k = obs_key(OBS_A)
    mem.store(0, k, 2, logits=logits_with(2, 1.0))
    # +0.25 (exact in binary) is not more than θ_q: executed this step, then the entry is deleted
    a = mem.decide(0, k, training=True, rng=NoDraw(), budget_left=5, logits=logits_with(2, 1.25))
    assert a == 2 and mem.n_entries(0) == 0 and mem.n_deleted == [1, 0] and mem.n_reuse == [1, 0]
    # the state is a miss again: no KeyError anywhere, and a new ask records a new q0
    assert (
        mem.decide(0, k, training=True, rng=NoDraw(), budget_left=5, logits=logits_with(2, 0.0))
        is None
    )
    assert mem.wants_advice(0, k, rng=NoDraw())
    mem.store(0, k, 3, logits=logits_with(3, -2.0))
    assert mem.entry(0, k).value_at_ask == -2.0


def test_qchange_eaa_evaluation_never_deletes() -> None:
    mem = memory(rule="qchange")
    k = obs_key(OBS_A)
    mem.store(0, k, 2, logits=logits_with(2, 1.0))
    assert (
        mem.decide(0, k, training=False, rng=NoDraw(), budget_left=0, logits=logits_with(2, -5.0))
        == 2
    )
    assert mem.decide(0, k, training=False, rng=NoDraw(), budget_left=0) == 2  # no logits needed
    assert mem.n_entries(0) == 1 and mem.n_deleted == [0, 0]


def test_qchange_keyerror_guard() -> None:
    """The original's `del advice_dict[o]` on a state without advice must not raise."""
    mem = memory(rule="qchange", variant="zhu")
    k, other = obs_key(OBS_A), obs_key(OBS_B)
    assert not mem.after_update(0, other, 1, 0.0, 5.0)  # never stored
    mem.store(0, k, 2)
    assert not mem.after_update(0, k, 4, 0.0, 5.0)  # another action than the stored one
    assert not mem.after_update(1, k, 2, 0.0, 5.0)  # another agent's memory
    eaa = memory(rule="qchange")
    # a miss with logits, in training, changes nothing and raises nothing
    assert (
        eaa.decide(0, other, training=True, rng=NoDraw(), budget_left=1, logits=np.zeros(6)) is None
    )
    assert eaa.n_deleted == [0, 0]


def test_qchange_zhu_reuse_is_earned_by_a_q_increase_and_consumed() -> None:
    mem = memory(rule="qchange", variant="zhu", qchange_threshold=0.25, ask_probability=1.0)
    k = obs_key(OBS_A)
    mem.start_episode()
    mem.store(0, k, 2)
    # not earned yet: no reuse (falls through to asking, which is once per episode)
    assert mem.decide(0, k, training=True, rng=NoDraw(), budget_left=5) is None
    assert not mem.wants_advice(0, k, rng=NoDraw())
    # the TD update of the advised (o, 2) raised Q by exactly θ_q: not more, not earned
    assert not mem.after_update(0, k, 2, 0.5, 0.75)
    assert mem.decide(0, k, training=True, rng=NoDraw(), budget_left=5) is None
    # raised by 0.375: earned, the next visit reuses and consumes it
    assert mem.after_update(0, k, 2, 0.5, 0.875)
    assert mem.decide(0, k, training=False, rng=NoDraw(), budget_left=5) == 2  # eval: kept
    assert mem.decide(0, k, training=True, rng=NoDraw(), budget_left=5) == 2
    assert mem.decide(0, k, training=True, rng=NoDraw(), budget_left=5) is None
    # a decrease earns nothing; there are no deletions in Zhu's rule
    assert not mem.after_update(0, k, 2, 0.6, 0.4)
    assert mem.n_entries(0) == 1 and mem.n_deleted == [0, 0]


def test_after_update_is_a_no_op_outside_zhu_qchange() -> None:
    for kw in ({"rule": "qchange"}, {"rule": "reuse-budget", "variant": "zhu"}):
        mem = memory(**kw)
        k = obs_key(OBS_A)
        mem.store(0, k, 1, logits=logits_with(1, 0.0))
        assert not mem.after_update(0, k, 1, 0.0, 10.0)


# --- asking, agents, masks


def test_ask_coin_eaa_only_on_a_miss() -> None:
    mem = memory(rule="reuse-budget", ask_probability=0.2)
    k = obs_key(OBS_A)
    assert mem.wants_advice(0, k, rng=Fixed(0.19))
    assert not mem.wants_advice(0, k, rng=Fixed(0.2))
    mem.store(0, k, 1)
    assert not mem.wants_advice(0, k, rng=NoDraw())  # a hit: no coin, never re-asked
    never = memory(rule="reuse-budget", ask_probability=0.0)
    assert not never.wants_advice(0, k, rng=NoDraw())


def test_memory_never_crosses_agents_unless_shared() -> None:
    k = obs_key(OBS_A)
    mem = memory(rule="reuse-budget", ask_probability=1.0)
    mem.store(0, k, 3)
    assert mem.decide(1, k, training=True, rng=NoDraw(), budget_left=1) is None
    assert mem.wants_advice(1, k, rng=NoDraw())  # a miss for the engineer
    assert (mem.n_entries(0), mem.n_entries(1)) == (1, 0)
    shared = memory(rule="reuse-budget", shared_between_agents=True)
    shared.store(0, k, 3)
    assert shared.decide(1, k, training=True, rng=NoDraw(), budget_left=1) == 3
    assert shared.entry(0, k).reuse_left == shared.config.reuse_budget - 1  # one shared budget
    assert (shared.n_entries(0), shared.n_entries(1)) == (1, 1)
    assert shared.n_reuse == [0, 1] and shared.n_stored == [1, 0]


def test_masked_stored_action_is_not_reused() -> None:
    k = obs_key(OBS_A)
    shared = memory(rule="reuse-budget", shared_between_agents=True, reuse_budget=5)
    shared.store(0, k, 5)  # the medic's triage
    engineer_mask = np.array([1, 1, 1, 1, 1, 0], dtype=np.int8)
    assert (
        shared.decide(1, k, training=True, rng=NoDraw(), budget_left=1, mask=engineer_mask) is None
    )
    assert shared.entry(1, k).reuse_left == 5 and shared.n_masked == [0, 1]
    assert not shared.wants_advice(1, k, rng=NoDraw())  # eaa: the engineer acts alone
    medic_mask = np.ones(6, dtype=np.int8)
    assert shared.decide(0, k, training=True, rng=NoDraw(), budget_left=1, mask=medic_mask) == 5


# --- config errors


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"rule": "q-change"}, "'rule' must be one of qchange, decay-reuse, reuse-budget"),
        ({"variant": "torrey"}, "'variant' must be one of eaa, zhu"),
        ({"ask_probability": 1.5}, "'ask_probability' must be a float in \\[0, 1\\]; got 1.5."),
        ({"ask_probability": True}, "'ask_probability'"),
        ({"decay_rate": -0.1}, "'decay_rate' must be a float in \\[0, 1\\]"),
        ({"reuse_budget": 0}, "'reuse_budget' must be an int >= 1; got 0."),
        ({"reuse_budget": 2.5}, "'reuse_budget' must be an int >= 1"),
        ({"qchange_threshold": float("nan")}, "'qchange_threshold' must be a finite number"),
        ({"shared_between_agents": 1}, "'shared_between_agents' must be a bool"),
        ({"reuse_after_budget": "no"}, "'reuse_after_budget' must be None or a bool"),
        ({"legacy_ask_not_executed": None}, "'legacy_ask_not_executed' must be a bool"),
    ],
)
def test_bad_config_raises_config_error(kw: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        ReuseConfig(**kw)


def test_bad_n_agents_and_defaults_errors() -> None:
    with pytest.raises(ConfigError, match="'n_agents' must be an int >= 1; got 0."):
        ReuseMemory(ReuseConfig(), n_agents=0)
    with pytest.raises(ConfigError, match="'rule'"):
        default_reuse_config("4room", "budget")
