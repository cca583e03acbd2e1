"""USAR env: hand-checked rules (spec/usar_original.md §1); the library checkers are in
test_env_contract.py."""

from __future__ import annotations

import numpy as np
import pytest

from eaa_cli.envs import make
from eaa_cli.envs.usar import MASKS, MOVES, UsarConfig, UsarEnv

ENV_ROWS = [
    ("usar-4room", {}),
    ("usar-4room-norubble", {}),
    ("usar-4room-rubble3", {}),
    ("usar-14room", {}),
    ("usar-14room", {"legacy_moves": True}),
]
ROW_IDS = [f"{env_id}{'-' + '-'.join(kw) if kw else ''}" for env_id, kw in ENV_ROWS]

MEDIC, ENGINEER = 0, 1
UP, RIGHT, DOWN, LEFT, TRIAGE4, DIG4 = range(6)
N, NE, E, SE, S, SW, W, NW, TRIAGE14, DIG14 = range(10)


def _env4(**kwargs: object) -> UsarEnv:
    return UsarEnv(UsarConfig(layout="4room", **kwargs))


def _env14(**kwargs: object) -> UsarEnv:
    return UsarEnv(UsarConfig(layout="14room", n_victims=2, episode_limit=50, **kwargs))


# The library checkers (PettingZoo's parallel, seed, AEC and state tests) run on every env id
# and on ENV_ROWS' variants in test_env_contract.py.


# ----------------------------------------------------------------------------------------------
# transitions
# ----------------------------------------------------------------------------------------------

# spec §1.2: "0 -right-> 1, 0 -down-> 3, 1 -left-> 0, 1 -down-> 2, 2 -up-> 1, 2 -left-> 3,
# 3 -up-> 0, 3 -right-> 2"; every other move stays.
MOVES_4ROOM = {
    (0, RIGHT): 1,
    (0, DOWN): 3,
    (1, LEFT): 0,
    (1, DOWN): 2,
    (2, UP): 1,
    (2, LEFT): 3,
    (3, UP): 0,
    (3, RIGHT): 2,
}
# spec §1.3 intended edges: (a, b, move a->b, move b->a)
EDGES_14ROOM = [
    (0, 4, 0, 4),
    (1, 5, 0, 4),
    (2, 6, 0, 4),
    (3, 7, 0, 4),
    (4, 8, 7, 3),
    (5, 8, 1, 5),
    (6, 9, 7, 3),
    (7, 9, 1, 5),
    (8, 9, 6, 2),
    (8, 10, 1, 5),
    (8, 11, 7, 3),
    (9, 12, 1, 5),
    (9, 13, 7, 3),
]
MOVES_14ROOM = {(a, ab): b for a, b, ab, _ in EDGES_14ROOM} | {
    (b, ba): a for a, b, _, ba in EDGES_14ROOM
}
OVERSHOOT = {(4, NW): 11, (5, NE): 10, (6, NW): 13, (7, NE): 12}
# spec §1.3 "effective directed adjacency" of the original code
LEGACY_ADJACENCY = {
    0: [4],
    1: [5],
    2: [6],
    3: [7],
    4: [0, 11],
    5: [1, 10],
    6: [2, 13],
    7: [3, 12],
    8: [10, 4, 5, 9, 11],
    9: [12, 8, 6, 7, 13],
    10: [8],
    11: [8],
    12: [9],
    13: [9],
}


def _moved(env: UsarEnv, room: int, action: int) -> tuple[int, int]:
    """Both agents start in ``room`` (a far victim keeps the episode alive) and take ``action``."""
    far = (room + 2) % env.n_rooms
    env.reset_arrays_to(rooms=(room, room), victim_rooms=[far], rubble_rooms=[far])
    env.step_arrays([action, action])
    return env.agent_rooms


@pytest.mark.parametrize("room", range(4))
@pytest.mark.parametrize("action", range(6))
def test_every_4room_move(room: int, action: int) -> None:
    expected = MOVES_4ROOM.get((room, action), room)
    assert _moved(_env4(), room, action) == (expected, expected)


@pytest.mark.parametrize(("a", "b", "move_ab", "move_ba"), EDGES_14ROOM)
def test_every_14room_edge_both_directions(a: int, b: int, move_ab: int, move_ba: int) -> None:
    env = _env14()
    assert _moved(env, a, move_ab) == (b, b)
    assert _moved(env, b, move_ba) == (a, a)


def test_14room_moves_off_the_graph_stay() -> None:
    env = _env14()
    for room in range(14):
        for action in range(10):
            expected = MOVES_14ROOM.get((room, action), room)
            assert _moved(env, room, action) == (expected, expected), (room, action)


@pytest.mark.parametrize(("start", "action"), sorted(OVERSHOOT))
def test_legacy_overshoot_moves(start: int, action: int) -> None:
    assert _moved(_env14(legacy_moves=True), start, action) == (OVERSHOOT[start, action],) * 2
    intended = MOVES_14ROOM[start, action]
    assert intended in (8, 9)
    assert _moved(_env14(), start, action) == (intended, intended)


def test_legacy_moves_equal_the_original_effective_adjacency() -> None:
    env = _env14(legacy_moves=True)
    for room in range(14):
        reached = [
            _moved(env, room, a)[0] for a in range(8) if MASKS["14room"][MEDIC, room, a] == 1
        ]
        assert sorted(reached) == sorted(LEGACY_ADJACENCY[room]), room


def test_illegal_move_stays_and_does_not_raise() -> None:
    env = _env4()
    obs, masks = env.reset_arrays_to(rooms=(0, 0), victim_rooms=[2], rubble_rooms=[2])
    assert masks[MEDIC, UP] == 0 and masks[MEDIC, LEFT] == 0
    _, _, reward, terminated, truncated, healed = env.step_arrays([UP, LEFT])
    assert env.agent_rooms == (0, 0)
    assert (reward, terminated, truncated, healed) == (0.0, False, False, 0)


# ----------------------------------------------------------------------------------------------
# masks
# ----------------------------------------------------------------------------------------------

# spec §1.2 table
MASKS_4ROOM = {
    "medic": ["011010", "001110", "100110", "110010"],
    "engineer": ["011001", "001101", "100101", "110001"],
}
# spec §1.3 table (medic); the engineer's is identical with bit 8 replaced by bit 9
MEDIC_14ROOM = {
    **dict.fromkeys((0, 1, 2, 3), "1000000010"),
    **dict.fromkeys((4, 6), "0000100110"),
    **dict.fromkeys((5, 7), "0100100010"),
    8: "0101011110",
    9: "0111010110",
    **dict.fromkeys((10, 12), "0000010010"),
    **dict.fromkeys((11, 13), "0001000010"),
}
MASKS_14ROOM = {
    "medic": [MEDIC_14ROOM[r] for r in range(14)],
    "engineer": [MEDIC_14ROOM[r][:8] + "01" for r in range(14)],
}


def _bits(mask: np.ndarray) -> str:
    return "".join(str(int(b)) for b in mask)


@pytest.mark.parametrize(
    ("env", "table"),
    [(_env4(), MASKS_4ROOM), (_env14(), MASKS_14ROOM), (_env14(legacy_moves=True), MASKS_14ROOM)],
    ids=["4room", "14room", "14room-legacy"],
)
def test_masks_equal_the_spec_tables_in_every_room(env: UsarEnv, table: dict) -> None:
    for medic_room in range(env.n_rooms):
        engineer_room = (medic_room + 1) % env.n_rooms
        _, masks = env.reset_arrays_to(rooms=(medic_room, engineer_room))
        assert _bits(masks[MEDIC]) == table["medic"][medic_room]
        assert _bits(masks[ENGINEER]) == table["engineer"][engineer_room]


@pytest.mark.parametrize("layout", ["4room", "14room"])
def test_mask_move_bits_are_exactly_the_moves_that_leave_the_room(layout: str) -> None:
    n_moves = MASKS[layout].shape[2] - 2
    for agent in (MEDIC, ENGINEER):
        for room, row in enumerate(MOVES[layout]):
            legal = [int(row[a] != room) for a in range(n_moves)]
            assert MASKS[layout][agent, room, :n_moves].tolist() == legal


def test_masks_follow_the_agents_after_a_step() -> None:
    env = _env4()
    env.reset_arrays_to(rooms=(0, 2), victim_rooms=[1], rubble_rooms=[1])
    _, masks, *_ = env.step_arrays([RIGHT, LEFT])  # medic 0 -> 1, engineer 2 -> 3
    assert _bits(masks[MEDIC]) == MASKS_4ROOM["medic"][1]
    assert _bits(masks[ENGINEER]) == MASKS_4ROOM["engineer"][3]


# ----------------------------------------------------------------------------------------------
# role actions, reward, episode end
# ----------------------------------------------------------------------------------------------


def test_triage_with_rubble_present_does_nothing() -> None:
    env = _env4()
    env.reset_arrays_to(rooms=(0, 1), victim_rooms=[0], rubble_rooms=[0])
    _, _, reward, terminated, _, healed = env.step_arrays([TRIAGE4, DIG4])  # engineer digs room 1
    assert (reward, healed, terminated) == (0.0, 0, False)
    assert env.victim_rooms == (0,) and env.rubble_rooms == (0,)


def test_same_step_dig_does_not_help_the_medic_next_step_heal_does() -> None:
    env = _env4()
    env.reset_arrays_to(rooms=(0, 0), victim_rooms=[0], rubble_rooms=[0])
    _, _, reward, terminated, _, healed = env.step_arrays([TRIAGE4, DIG4])
    assert (reward, healed, terminated) == (0.0, 0, False)
    assert env.rubble_rooms == () and env.victim_rooms == (0,)
    _, _, reward, terminated, _, healed = env.step_arrays([TRIAGE4, UP])  # engineer: illegal move
    assert (reward, healed, terminated) == (10.0, 1, True)


def test_medic_moves_then_heals_in_its_new_room() -> None:
    env = _env4(n_rubble=0)
    env.reset_arrays_to(rooms=(0, 2), victim_rooms=[1])
    # a move and a triage cannot happen in one action: moving into the room and triage are two steps
    _, _, reward, *_ = env.step_arrays([RIGHT, UP])
    assert reward == 0.0 and env.agent_rooms == (1, 1)
    _, _, reward, terminated, _, healed = env.step_arrays([TRIAGE4, DIG4])
    assert (reward, terminated, healed) == (10.0, True, 1)


def test_engineer_triage_and_medic_dig_are_no_ops() -> None:
    env = _env4()
    env.reset_arrays_to(rooms=(1, 0), victim_rooms=[0], rubble_rooms=[1])
    _, masks, reward, terminated, _, healed = env.step_arrays([DIG4, TRIAGE4])
    assert masks[MEDIC, DIG4] == 0 and masks[ENGINEER, TRIAGE4] == 0
    assert (reward, healed, terminated) == (0.0, 0, False)
    assert env.victim_rooms == (0,) and env.rubble_rooms == (1,)
    assert env.agent_rooms == (1, 0)


def test_reward_is_ten_per_heal_and_both_agents_get_it() -> None:
    # Two heals in one step are impossible (one medic, victims in distinct rooms), so the
    # 14-room team heals its two victims on two steps: +10 each, 20 in total.
    env = _env14(n_rubble=0)
    env.reset_arrays_to(rooms=(9, 9), victim_rooms=[12, 9])
    obs, rewards, terms, truncs, infos = env.step({"medic": TRIAGE14, "engineer": DIG14})
    assert rewards == {"medic": 10.0, "engineer": 10.0}
    assert infos["medic"]["healed"] == 1 and not terms["medic"]
    env.step({"medic": NE, "engineer": E})  # 9 -NE-> 12, 9 -E-> 8
    assert env.agent_rooms == (12, 8)
    obs, rewards, terms, truncs, infos = env.step({"medic": TRIAGE14, "engineer": DIG14})
    assert rewards == {"medic": 10.0, "engineer": 10.0}
    assert terms == {"medic": True, "engineer": True} and truncs == {
        "medic": False,
        "engineer": False,
    }
    assert infos == {"medic": {"healed": 1, "room": 12}, "engineer": {"healed": 1, "room": 8}}
    assert env.agents == []


def test_heal_alone_does_not_terminate_a_rubble_env() -> None:
    env = _env4()
    env.reset_arrays_to(rooms=(0, 0), victim_rooms=[0], rubble_rooms=[0, 1])
    env.step_arrays([TRIAGE4, DIG4])  # dig room 0
    *_, reward, terminated, truncated, _ = env.step_arrays([TRIAGE4, RIGHT])  # heal; engineer -> 1
    assert (reward, terminated, truncated) == (10.0, False, False)
    *_, reward, terminated, truncated, _ = env.step_arrays([TRIAGE4, DIG4])  # last rubble
    assert (reward, terminated, truncated) == (0.0, True, False)


def test_no_rubble_env_terminates_on_the_heal() -> None:
    env = _env4(n_rubble=0)
    env.reset_arrays_to(rooms=(3, 3), victim_rooms=[3])
    *_, reward, terminated, truncated, _ = env.step_arrays([TRIAGE4, DIG4])
    assert (reward, terminated, truncated) == (10.0, True, False)


def test_truncation_exactly_at_the_limit() -> None:
    env = _env4(episode_limit=3)
    env.reset_arrays_to(rooms=(0, 0), victim_rooms=[2], rubble_rooms=[2])
    ends = [env.step_arrays([TRIAGE4, DIG4])[3:5] for _ in range(3)]
    assert ends == [(False, False), (False, False), (False, True)]
    with pytest.raises(AssertionError, match="reset"):
        env.step_arrays([TRIAGE4, DIG4])


def test_termination_on_the_last_step_is_not_a_truncation() -> None:
    env = _env4(episode_limit=1)
    env.reset_arrays_to(rooms=(0, 0), victim_rooms=[0])
    *_, terminated, truncated, _ = env.step_arrays([TRIAGE4, DIG4])
    assert (terminated, truncated) == (True, False)


def test_out_of_range_action_is_a_contract_violation() -> None:
    env = _env4()
    env.reset_arrays(seed=0)
    with pytest.raises(AssertionError, match="invalid"):
        env.step_arrays([6, 0])


# ----------------------------------------------------------------------------------------------
# beliefs and state
# ----------------------------------------------------------------------------------------------


def _block(obs_row: np.ndarray, room: int) -> list[float]:
    return obs_row[4 * room : 4 * room + 4].tolist()


def test_stale_rubble_flag_after_the_teammate_cleared_the_room() -> None:
    env = _env4()
    obs, _ = env.reset_arrays_to(rooms=(0, 0), victim_rooms=[2], rubble_rooms=[0, 2])
    assert _block(obs[MEDIC], 0) == [0, 1, 1, 1]
    obs, *_ = env.step_arrays([RIGHT, DIG4])  # medic leaves for room 1, engineer clears room 0
    assert _block(obs[MEDIC], 0) == [0, 1, 0, 0]  # stale: still believes rubble, no presence
    assert _block(obs[MEDIC], 1) == [0, 0, 1, 0]
    assert _block(obs[ENGINEER], 0) == [0, 0, 0, 1]
    obs, *_ = env.step_arrays([LEFT, TRIAGE4])  # medic comes back and sees the cleared room
    assert _block(obs[MEDIC], 0) == [0, 0, 1, 1]
    assert _block(obs[MEDIC], 1) == [0, 0, 0, 0]


def test_presence_flags_only_in_the_current_room() -> None:
    env = _env4()
    obs, _ = env.reset_arrays_to(rooms=(0, 1), victim_rooms=[3], rubble_rooms=[3])
    assert obs[MEDIC].tolist() == [0, 0, 1, 0] + [0] * 12  # teammate not visible next door
    assert obs[ENGINEER].tolist() == [0] * 4 + [0, 0, 0, 1] + [0] * 8
    obs, *_ = env.step_arrays([TRIAGE4, LEFT])  # engineer joins the medic in room 0
    assert obs[MEDIC].tolist() == [0, 0, 1, 1] + [0] * 12
    assert obs[ENGINEER].tolist() == [0, 0, 1, 1] + [0] * 12  # room 1 seen empty, presence gone
    obs, *_ = env.step_arrays([DOWN, RIGHT])  # medic -> 3, engineer -> 1
    for agent, room in ((MEDIC, 3), (ENGINEER, 1)):
        presence = [i for i in range(16) if i % 4 in (2, 3) and obs[agent, i] == 1]
        assert presence == [4 * room + 2 + agent]


def test_buried_victim_is_invisible_until_dug() -> None:
    env = _env4()
    obs, _ = env.reset_arrays_to(rooms=(2, 2), victim_rooms=[2], rubble_rooms=[2])
    assert _block(obs[MEDIC], 2) == [0, 1, 1, 1] and _block(obs[ENGINEER], 2) == [0, 1, 1, 1]
    obs, *_ = env.step_arrays([TRIAGE4, DIG4])
    assert _block(obs[MEDIC], 2) == [1, 0, 1, 1] and _block(obs[ENGINEER], 2) == [1, 0, 1, 1]
    obs, *_ = env.step_arrays([TRIAGE4, DIG4])
    assert _block(obs[MEDIC], 2) == [0, 0, 1, 1]  # healed: no victim left to see


@pytest.mark.parametrize("make_env", [_env4, _env14], ids=["4room", "14room"])
def test_belief_is_zero_after_reset_except_the_current_room(make_env) -> None:
    env = make_env()
    rng = np.random.default_rng(0)
    for seed in range(20):
        obs, masks = env.reset_arrays(seed=seed)
        rooms = env.agent_rooms
        for agent in (MEDIC, ENGINEER):
            others = [i for i in range(env.obs_dim) if i // 4 != rooms[agent]]
            assert not obs[agent, others].any()
            assert obs[agent, 4 * rooms[agent] + 2 + agent] == 1
        for _ in range(5):  # play a little, so the next reset has something to forget
            actions = [rng.choice(np.flatnonzero(m)) for m in masks]
            obs, masks, _, terminated, truncated, _ = env.step_arrays(actions)
            if terminated or truncated:
                break


def test_state_layout_on_a_hand_set_situation() -> None:
    env = _env4()
    env.reset_arrays_to(rooms=(1, 2), victim_rooms=[3], rubble_rooms=[2, 3])
    truth = [0, 0, 0, 0] + [0, 0, 1, 0] + [0, 1, 0, 1] + [1, 1, 0, 0]
    views = [0, 0, 1, 0] + [0, 1, 0, 1]
    belief_medic = [0, 0, 0, 0] + [0, 0, 1, 0] + [0] * 8
    belief_engineer = [0] * 8 + [0, 1, 0, 1] + [0] * 4
    state = env.state()
    assert state.dtype == np.float32 and state.shape == (56,)
    assert state.tolist() == truth + views + belief_medic + belief_engineer
    env.step_arrays([DOWN, DIG4])  # medic -> 2 with the engineer, who clears room 2
    state = env.state()
    assert state[:16].tolist() == [0] * 8 + [0, 0, 1, 1] + [1, 1, 0, 0]
    assert state[16:24].tolist() == [0, 0, 1, 1] * 2
    assert state[24:40].tolist() == [0, 0, 0, 0] + [0, 0, 0, 0] + [0, 0, 1, 1] + [0] * 4
    assert state[40:56].tolist() == [0] * 8 + [0, 0, 1, 1] + [0] * 4


def test_14room_state_layout() -> None:
    env = _env14()
    env.reset_arrays_to(rooms=(9, 8), victim_rooms=[13], rubble_rooms=[13, 0])
    state = env.state()
    assert state.shape == (176,) and env.state_dim == 176 and env.obs_dim == 56
    truth = np.zeros((14, 4))
    truth[13, :2] = 1
    truth[0, 1] = 1
    truth[9, 2] = 1
    truth[8, 3] = 1
    assert state[:56].tolist() == truth.ravel().tolist()
    assert state[56:64].tolist() == [0, 0, 1, 0, 0, 0, 0, 1]
    assert np.flatnonzero(state[64:120]).tolist() == [4 * 9 + 2]
    assert np.flatnonzero(state[120:176]).tolist() == [4 * 8 + 3]
    assert env.state_names[4 * 13] == "true room 13: victim present"
    assert env.state_names[64 + 4 * 9 + 2] == "medic belief, hallway 9: medic here"


# ----------------------------------------------------------------------------------------------
# starting state, seeding
# ----------------------------------------------------------------------------------------------


def _rollout(env: UsarEnv, seed: int, n_episodes: int = 5) -> list:
    """Observations, rewards and states of a few episodes under a seeded random masked policy."""
    rng = np.random.default_rng(123)
    trace = []
    for ep in range(n_episodes):
        obs, masks = env.reset_arrays(seed=seed if ep == 0 else None)
        trace.append((obs.tolist(), env.state().tolist()))
        while True:
            actions = [int(rng.choice(np.flatnonzero(m))) for m in masks]
            obs, masks, reward, terminated, truncated, _ = env.step_arrays(actions)
            trace.append((obs.tolist(), reward, env.state().tolist()))
            if terminated or truncated:
                break
    return trace


@pytest.mark.parametrize("make_env", [_env4, _env14], ids=["4room", "14room"])
def test_same_seed_same_trajectory_different_seed_differs(make_env) -> None:
    assert _rollout(make_env(), 7) == _rollout(make_env(), 7)
    assert _rollout(make_env(), 7) != _rollout(make_env(), 8)


def _starts(env: UsarEnv, n: int) -> list[tuple]:
    """The starting situations of ``n`` unseeded resets."""
    out = []
    for _ in range(n):
        env.reset_arrays()
        out.append((env.agent_rooms, env.victim_rooms, env.rubble_rooms))
    return out


def test_reset_without_seed_continues_the_stream() -> None:
    a, b = _env4(n_rubble=2), _env4(n_rubble=2)
    a.reset_arrays(seed=11)
    b.reset(seed=11)
    assert _starts(a, 10) == _starts(b, 10)
    c = _env4(n_rubble=2)
    c.reset_arrays(seed=11)
    first = (c.agent_rooms, c.victim_rooms, c.rubble_rooms)
    assert any(s != first for s in _starts(c, 10))  # no silent re-seeding
    generator = c.np_random
    c.reset_arrays()
    assert c.np_random is generator


def test_4room_start_distribution() -> None:
    env = _env4(n_rubble=3)
    env.reset_arrays(seed=0)
    starts = _starts(env, 400)
    for _, victims, rubble in starts:
        assert set(victims) <= set(rubble) and len(rubble) == 3  # the victim is always buried
    assert len({rooms for rooms, _, _ in starts}) == 16  # independent rooms, co-location included
    assert {victims for _, victims, _ in starts} == {(0,), (1,), (2,), (3,)}
    env = _env4(n_rubble=0)
    env.reset_arrays(seed=0)
    starts = _starts(env, 200)
    assert {victims for _, victims, _ in starts} == {(0,), (1,), (2,), (3,)}
    assert {rubble for _, _, rubble in starts} == {()}
    env = _env4()
    env.reset_arrays(seed=0)
    assert env.rubble_rooms == (0, 1, 2, 3)


def test_14room_start_state() -> None:
    env = _env14()
    env.reset_arrays(seed=0)
    victim_rooms = set()
    for rooms, victims, rubble in _starts(env, 300):
        assert rooms == (9, 9)
        assert rubble == (0, 1, 2, 3, 4, 5, 6, 7, 10, 11, 12, 13)
        assert len(victims) == 2
        victim_rooms |= set(victims)
    assert victim_rooms == {0, 1, 2, 3, 4, 5, 6, 7, 10, 11, 12, 13}
    env = _env14(n_rubble=3)
    env.reset_arrays(seed=0)
    assert len(env.rubble_rooms) == 3 and not {8, 9} & set(env.rubble_rooms)


# ----------------------------------------------------------------------------------------------
# attributes, spaces, fast path, rendering
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("env_id", "kwargs"), ENV_ROWS, ids=ROW_IDS)
def test_names_match_the_dimensions(env_id: str, kwargs: dict) -> None:
    env = make(env_id, **kwargs)
    assert len(env.feature_names) == env.obs_dim == 4 * env.n_rooms
    assert len(env.state_names) == env.state_dim == 12 * env.n_rooms + 8
    assert len(set(env.feature_names)) == env.obs_dim and len(set(env.state_names)) == env.state_dim
    assert len(env.action_names) == env.n_actions
    assert env.action_names[-2:] == ("triage", "dig")


def test_feature_and_action_names() -> None:
    env4, env14 = _env4(), _env14()
    assert env4.feature_names[:4] == (
        "room 0: victim seen",
        "room 0: rubble seen",
        "room 0: medic here",
        "room 0: engineer here",
    )
    assert env4.feature_names[9] == "room 2: rubble seen"
    assert env14.feature_names[4 * 8 + 2] == "hallway 8: medic here"
    assert env14.feature_names[4 * 9 + 3] == "hallway 9: engineer here"
    assert env14.feature_names[4 * 13 + 1] == "room 13: rubble seen"
    assert env4.action_names == ("up", "right", "down", "left", "triage", "dig")
    assert env14.action_names == ("N", "NE", "E", "SE", "S", "SW", "W", "NW", "triage", "dig")
    assert (env4.n_actions, env4.obs_dim, env4.state_dim) == (6, 16, 56)
    assert (env14.n_actions, env14.obs_dim, env14.state_dim) == (10, 56, 176)


def test_spaces_are_built_once_and_contain_the_observations() -> None:
    env = _env14()
    obs, _ = env.reset(seed=0)
    for agent in env.possible_agents:
        assert env.observation_space(agent) is env.observation_space(agent)
        assert env.action_space(agent) is env.action_space(agent)
        assert env.observation_space(agent).contains(obs[agent])
        assert env.action_space(agent).n == 10
    assert env.observation_space("medic") is not env.observation_space("engineer")
    assert env.state_space.contains(env.state())


def test_pettingzoo_methods_wrap_the_fast_path() -> None:
    a, b = _env4(), _env4()
    obs_dicts, infos = a.reset(seed=3)
    obs, masks = b.reset_arrays(seed=3)
    for i, agent in enumerate(a.possible_agents):
        assert obs_dicts[agent]["observation"].tolist() == obs[i].tolist()
        assert obs_dicts[agent]["action_mask"].tolist() == masks[i].tolist()
        assert infos[agent] == {"healed": 0, "room": a.agent_rooms[i]}
    obs_dicts, rewards, *_ = a.step({"medic": 1, "engineer": 2})
    obs, masks, reward, *_ = b.step_arrays([1, 2])
    assert obs_dicts["engineer"]["observation"].tolist() == obs[1].tolist()
    assert rewards["medic"] == reward
    assert a.state().tolist() == b.state().tolist()


def test_fast_path_returns_fresh_arrays() -> None:
    env = _env4()
    obs0, masks0 = env.reset_arrays_to(rooms=(0, 0), victim_rooms=[2], rubble_rooms=[2])
    kept = obs0.copy()
    obs0[:] = 7.0
    masks0[:] = 0
    obs1, masks1, *_ = env.step_arrays([TRIAGE4, DIG4])
    assert obs1.tolist() == kept.tolist() and masks1.any()
    obs2, masks2, *_ = env.step_arrays([TRIAGE4, DIG4])
    assert not np.shares_memory(obs1, obs2) and not np.shares_memory(masks1, masks2)
    state = env.state()
    state[:] = 5.0
    assert env.state().max() == 1.0
    assert obs1.dtype == np.float32 and masks1.dtype == np.int8 and obs1.shape == (2, 16)


def test_render_ansi_picture() -> None:
    env = UsarEnv(UsarConfig(), render_mode="ansi")
    env.reset_arrays_to(rooms=(0, 3), victim_rooms=[0], rubble_rooms=[0, 2])
    assert env.render() == (
        "t=0/15  victims left=1  rubble left=2\n"
        " 0v#M.  1....\n"
        " 3...E  2.#..\n"
        "cell = room, V victim / v buried victim, # rubble, M medic, E engineer"
    )
    env14 = UsarEnv(UsarConfig(layout="14room", n_victims=2, episode_limit=50), render_mode="ansi")
    env14.reset(seed=0)
    lines = env14.render().splitlines()
    assert len(lines) == 6 and "9..ME" in lines[2] and lines[2].index("9") < lines[2].index("8")


def test_render_without_mode_warns() -> None:
    env = _env4()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode='ansi'"):
        assert env.render() is None


@pytest.mark.parametrize("env_id", ["usar-4room", "usar-14room", "usar-4room-rubble3"])
def test_a_reset_with_the_last_seed_again_is_a_fresh_reset_with_it(env_id: str) -> None:
    """Re-using the last seed (an evaluation game) skips the draws but not their effect: the
    episode, the state and the generator are those of a fresh env reset with that seed."""
    env = make(env_id)
    for seed in [3, 3, 5, 3, 3, None, 3, 3]:
        got = env.reset_arrays(seed)
        if seed is None:
            continue
        fresh = make(env_id)
        want = fresh.reset_arrays(seed)
        assert all(np.array_equal(a, b) for a, b in zip(got, want, strict=True))
        assert np.array_equal(env.state(), fresh.state())
        assert env.np_random_seed == fresh.np_random_seed
        assert env.np_random.bit_generator.state == fresh.np_random.bit_generator.state
        for t in range(env.config.episode_limit):
            actions = [t % env.n_actions, (t * 7 + 1) % env.n_actions]
            a, b = env.step_arrays(actions), fresh.step_arrays(actions)
            assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
            if a[3] or a[4]:
                break
    env.np_random = np.random.default_rng(0)  # a generator set by hand, then the same seed
    fresh = make(env_id)
    assert all(
        np.array_equal(a, b)
        for a, b in zip(env.reset_arrays(3), fresh.reset_arrays(3), strict=True)
    )
    assert env.np_random.bit_generator.state == fresh.np_random.bit_generator.state
