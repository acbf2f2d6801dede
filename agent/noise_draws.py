"""Seeded random streams of the noisy perception components (`NoiseDraws`).

Its own module so that the detector (agent/embedded_perception.py) and the noise wrappers
(agent/noisy_perception.py, agent/perception_noise.py) draw from the same scheme.
"""

from __future__ import annotations

import numpy as np


class NoiseDraws:
    """Seeded random streams shared by the noisy components of one agent.

    `rng(step, key, salt)` depends only on (seed, episode key, step, key, salt): a frame gives
    the same draws however often and in whatever order it is queried. `reset(episode_key)`
    starts an episode (the agent resets its detector with the episode's key).
    """

    def __init__(self, seed: int = 0) -> None:
        self.seed = int(seed) & 0xFFFFFFFF
        self.episode_key = 0

    def reset(self, episode_key: int) -> None:
        self.episode_key = int(episode_key) & 0xFFFFFFFF

    def rng(self, step: int, key: int, salt: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, self.episode_key, max(int(step), 0), int(key) & 0xFFFFFFFF, salt])

    def episode_rng(self, key: int, salt: int) -> np.random.Generator:
        """A stream fixed for the whole episode (persistent biases)."""
        return np.random.default_rng([self.seed, self.episode_key, int(key) & 0xFFFFFFFF, salt, 0xE915])
