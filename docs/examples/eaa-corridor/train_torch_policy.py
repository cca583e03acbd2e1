"""Train a policy for corridor-v0 with plain torch (REINFORCE), outside eaa, and export it.

Stands for any policy trained elsewhere (CleanRL, RLlib, your own code): all eaa needs is a
``torch.export`` program that maps ``(n_agents, obs_dim)`` observations to action logits.
Usage: python train_torch_policy.py policy.pt2   (then: eaa import-teacher policy.pt2 --env corridor-v0)
"""

from __future__ import annotations

import sys

import numpy as np
import torch

from eaa_corridor import CorridorEnv


def train(episodes: int = 500, seed: int = 0, gamma: float = 0.9) -> torch.nn.Module:
    torch.manual_seed(seed)
    env = CorridorEnv()
    policy = torch.nn.Sequential(
        torch.nn.Linear(env.obs_dim, 32), torch.nn.Tanh(), torch.nn.Linear(32, env.n_actions)
    )
    optim = torch.optim.Adam(policy.parameters(), lr=0.01)
    baseline = 0.0  # running mean of the discounted returns
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed * 100_000 + episode)
        log_probs, rewards, done = [], [], False
        while not done:
            x = torch.as_tensor(obs["walker"]["observation"])[None]
            mask = torch.as_tensor(obs["walker"]["action_mask"], dtype=torch.bool)[None]
            logits = policy(x).masked_fill(~mask, -1e9)
            dist = torch.distributions.Categorical(logits=logits)
            action = dist.sample()
            log_probs.append(dist.log_prob(action))
            obs, reward, term, trunc, _ = env.step({"walker": int(action)})
            rewards.append(reward["walker"])
            done = term["walker"] or trunc["walker"]
        discounts = gamma ** np.arange(len(rewards))
        returns = np.cumsum((discounts * rewards)[::-1])[::-1] / discounts  # G_t
        advantage = torch.as_tensor(returns - baseline, dtype=torch.float32)
        baseline += 0.05 * (float(returns.mean()) - baseline)
        loss = -(torch.cat(log_probs) * advantage).sum()
        optim.zero_grad()
        loss.backward()
        optim.step()
    return policy


if __name__ == "__main__":
    out = sys.argv[1] if len(sys.argv) > 1 else "policy.pt2"
    policy = train()
    env = CorridorEnv()
    example = torch.zeros(len(env.possible_agents), env.obs_dim)  # one row per agent
    torch.export.save(torch.export.export(policy, (example,)), out)
    print(f"wrote {out}")
