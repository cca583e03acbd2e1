"""The original authors' trained COMA teachers run unchanged on our USAR envs.

This is the conformance check between the env's observation layout and rules and the original code:
the authors' weights (``reference/usar_legacy_teachers``) must load strictly into our networks and
score as they did in the original env (4-room no-rubble 10.0, seen-rubble ≈ 9.4). Skipped when the
reference data is absent.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from eaa_cli.envs import make
from eaa_cli.learners.coma import ComaActor, ComaCritic, ComaLearner, evaluate

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference"
TEACHERS = REFERENCE / "usar_legacy_teachers"

pytestmark = pytest.mark.skipif(not TEACHERS.is_dir(), reason=f"{TEACHERS} is absent")


def load_weights(layout: str, variant: str) -> tuple[dict, dict]:
    folder = TEACHERS / layout / variant
    return tuple(
        torch.load(folder / name, weights_only=True, map_location="cpu")
        for name in ("rnn_params.pkl", "critic_params.pkl")
    )


@pytest.mark.parametrize(
    ("layout", "env_id"), [("Simple_4_Room", "usar-4room-norubble"), ("14_Room", "usar-14room")]
)
@pytest.mark.parametrize("variant", ["no_rubble", "seen_rubble"])
def test_legacy_weights_load_strictly_into_our_networks(layout, env_id, variant):
    env = make(env_id)
    rnn, critic = load_weights(layout, variant)
    n_agents = len(env.possible_agents)
    actor = ComaActor(env.obs_dim + env.n_actions + n_agents, env.n_actions)
    crit = ComaCritic(
        env.state_dim + env.obs_dim + 2 * n_agents * env.n_actions + n_agents, env.n_actions
    )
    result_a = actor.load_state_dict(rnn, strict=True)
    result_c = crit.load_state_dict(critic, strict=True)
    assert not result_a.missing_keys and not result_a.unexpected_keys
    assert not result_c.missing_keys and not result_c.unexpected_keys
    learner = ComaLearner.from_legacy(
        rnn, critic, obs_dim=env.obs_dim, state_dim=env.state_dim, n_actions=env.n_actions
    )
    assert torch.equal(learner.actor.rnn.weight_hh, rnn["rnn.weight_hh"])
    assert torch.equal(learner.target_critic.fc1.weight, critic["fc1.weight"])


@pytest.mark.parametrize(
    ("variant", "env_id", "minimum"),
    [
        ("no_rubble", "usar-4room-norubble", 9.5),  # the original scores 10.0
        ("seen_rubble", "usar-4room-rubble3", 9.0),  # the original scores 9.4
    ],
)
def test_legacy_4room_teachers_score_as_in_the_original(variant, env_id, minimum):
    torch.set_num_threads(1)
    env = make(env_id)
    learner = ComaLearner.from_legacy(
        *load_weights("Simple_4_Room", variant),
        obs_dim=env.obs_dim,
        state_dim=env.state_dim,
        n_actions=env.n_actions,
    )
    returns = evaluate(env, learner, n_episodes=300, seed=0, greedy=True)
    assert returns.mean() >= minimum, f"{variant} on {env_id}: {returns.mean():.2f} < {minimum}"
