"""A Gymnasium environment of a sorting line, so that a learned speed policy can be
scored against the MPC on the same infeed.

Observation: the estimate of material per control volume (material-major, ``n*m``
units; from the camera and the Kalman filter, or the truth) followed by the belt speed
(volumes per step). Action: the speed change for the next step (volumes per step per
step, a 1-vector inside the formulation's acceleration limits). Reward: the step's true
value ($): sorted material at its price minus the opportunity cost of targeted material
that leaves unsorted. An episode is ``episode_steps`` steps (truncation, never
termination). ``reset(seed=s)`` fixes the infeed, the plant and the camera streams;
``reset(options={"line_seed": k})`` gives the infeed of ``lcv run --seed k``.
"""

from typing import Any, Dict, Optional, Tuple

import gymnasium as gym
import numpy as np

from ._lcv import Line


class SortingLineEnv(gym.Env):
    """One sorting line of a formulation (built-in name, path or TOML text)."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        formulation: str = "paper-3mat",
        episode_steps: int = 3600,
        observation: str = "estimate",
        plant: Optional[str] = None,
    ) -> None:
        if observation not in ("estimate", "truth"):
            raise ValueError(f"observation: {observation!r} is neither 'estimate' nor 'truth'")
        self._args = (formulation, episode_steps, plant, "camera" if observation == "estimate" else "truth")
        self._line = Line(formulation, episode_steps, 0, plant, self._args[3])
        lo, hi = self._line.action_bounds
        self.action_space = gym.spaces.Box(low=np.array([lo]), high=np.array([hi]), dtype=np.float64)
        self.observation_space = gym.spaces.Box(low=0.0, high=np.inf, shape=(self._line.obs_len,), dtype=np.float64)

    def reset(self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None) -> Tuple[np.ndarray, Dict[str, Any]]:
        super().reset(seed=seed)
        if options and "line_seed" in options:
            # The seed of `lcv run --seed` / `lcv.simulate(seed=...)`: the same infeed.
            episode_seed = int(options["line_seed"])
        else:
            episode_seed = int(self.np_random.integers(0, 2**63 - 1))
        obs = self._line.reset(episode_seed)
        return np.asarray(obs, dtype=np.float64), {"episode_seed": episode_seed}

    def step(self, action: Any) -> Tuple[np.ndarray, float, bool, bool, Dict[str, Any]]:
        u = float(np.asarray(action, dtype=np.float64).reshape(-1)[0])
        obs, reward, done = self._line.step(u)
        return np.asarray(obs, dtype=np.float64), float(reward), False, bool(done), {"speed": self._line.speed}
