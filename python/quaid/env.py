"""`TwinEnv`: the twin's training environment as a `gymnasium.Env`."""

from __future__ import annotations

import os

import gymnasium
import numpy as np

from quaid import _quaid


class TwinEnv(gymnasium.Env):
    """The quadruped on the in-process twin, one control period (50 ms) per step.

    `config`: a training configuration TOML (`learner/configs/*.toml`; None: the embedded
    default) — its `[observation]`, `[action]`, `[reward]`, `[heading]`, `[twin]` and
    `[run] episode_steps` apply. `mode`: "gait" (gait-prior actions) or "direct" (joint
    targets), over the file's `[action] mode`. Each `reset` starts an episode from where the
    robot stands, with a heading drawn by the configuration's strategy (or, with
    `options={"heading_offset_deg": d}`, `d` degrees from the current yaw: a test episode, as
    `quaid train`'s test rounds have them); `reset(seed=s)` starts on a fresh twin of seed `s`. An intervention (a fall, the platform's edge) truncates the
    episode, as `episode_steps` does; `info` holds the step's metrics by name.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, config: str | os.PathLike | None = None, mode: str | None = None, render_mode: str | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r}: only 'rgb_array'")
        self._env = _quaid.Env(None if config is None else os.fspath(config), mode)
        self._names = list(self._env.metric_names)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self._env.control_period_s)}
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (self._env.obs_dim,), np.float32)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (self._env.act_dim,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        offset = (options or {}).get("heading_offset_deg")
        obs = self._env.reset(seed, None if offset is None else float(offset))
        return np.asarray(obs, dtype=np.float32), {}

    def step(self, action):
        action = np.asarray(action, dtype=np.float32).reshape(-1)
        obs, reward, terminated, truncated, metrics = self._env.step(action.tolist())
        info = dict(zip(self._names, metrics))
        return np.asarray(obs, dtype=np.float32), float(reward), bool(terminated), bool(truncated), info

    def heading_offset_deg(self) -> float:
        """The episode's target heading from the yaw at its start, degrees."""
        return self._env.heading_offset_deg()

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        height, width, rgb = self._env.render()
        return np.frombuffer(bytes(rgb), dtype=np.uint8).reshape(height, width, 3)
