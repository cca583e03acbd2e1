"""Text pictures of an episode for people: reset an env, play seeded random actions, draw each step.

Any registered env whose ``render_mode="ansi"`` returns a string works (USAR, Pacman). Actions are
drawn uniformly among the available ones from a generator derived from the seed, so the same seed
always shows the same episode.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from eaa_cli.envs import make
from eaa_cli.errors import check_int
from eaa_cli.seeding import make_rng

__all__ = ["render_frames"]


def render_frames(env_id: str, *, seed: int = 0, steps: int = 0, **overrides: Any) -> list[str]:
    """The start of an episode of ``env_id`` (reset with ``seed``) and up to ``steps`` random steps.

    Returns one text frame per state shown (``steps + 1`` unless the episode ends first).
    """
    check_int("seed", seed, minimum=0)
    check_int("steps", steps, minimum=0)
    env = make(env_id, render_mode="ansi", **overrides)
    rng = make_rng(seed, "render")
    _, masks = env.reset_arrays(seed)
    frames = [str(env.render())]
    for _ in range(steps):
        actions = np.array([rng.choice(np.flatnonzero(row)) for row in np.asarray(masks)])
        _, masks, _, terminated, truncated = env.step_arrays(actions)[:5]
        frames.append(str(env.render()))
        if terminated or truncated:
            break
    return frames
