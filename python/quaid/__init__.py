"""quaid's digital twin of a low-cost servo quadruped as Gymnasium environments.

    import gymnasium, quaid
    env = gymnasium.make("quaid/Twin-v0")                        # gait-prior actions
    env = gymnasium.make("quaid/TwinDirect-v0", config="my.toml") # direct joint actions

Observation, action, reward, termination and truncation are those of `quaid train`'s
environment (the Rust `RobotEnv` over the in-process twin), configured by the same training
configuration files.
"""

import gymnasium

from quaid.env import TwinEnv

__all__ = ["TwinEnv"]

gymnasium.register(id="quaid/Twin-v0", entry_point="quaid.env:TwinEnv", kwargs={"mode": "gait"})
gymnasium.register(id="quaid/TwinDirect-v0", entry_point="quaid.env:TwinEnv", kwargs={"mode": "direct"})
