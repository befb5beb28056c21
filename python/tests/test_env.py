"""The Gymnasium environments against the Rust environment they wrap."""

import json
import os
import subprocess
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import quaid  # noqa: F401  (registers the environments)

ROOT = Path(__file__).resolve().parents[2]


def rust_rollout(mode: str, seed: int, steps: int) -> list[dict]:
    """The Rust environment's own steps (learner/lab/examples/rollout.rs), one dict per line."""
    quaid_bin = os.environ.get("QUAID_ROLLOUT")
    cmd = [quaid_bin] if quaid_bin else ["cargo", "run", "-q", "-p", "quaid-lab", "--example", "rollout", "--"]
    out = subprocess.run(cmd + ["--mode", mode, "--seed", str(seed), "--steps", str(steps)], cwd=ROOT, check=True, capture_output=True, text=True)
    return [json.loads(line) for line in out.stdout.splitlines()]


def action(t: int, n: int) -> np.ndarray:
    return np.array([((7 * t + 3 * i) % 11) / 5.5 - 1.0 for i in range(n)], dtype=np.float32)


@pytest.mark.parametrize("env_id", ["quaid/Twin-v0", "quaid/TwinDirect-v0"])
def test_the_environment_checker_passes(env_id):
    env = gymnasium.make(env_id).unwrapped
    check_env(env, skip_render_check=True)


@pytest.mark.parametrize(("env_id", "mode"), [("quaid/Twin-v0", "gait"), ("quaid/TwinDirect-v0", "direct")])
def test_a_seeded_rollout_is_the_rust_environments_bit_for_bit(env_id, mode):
    steps, seed = 200, 7
    expected = rust_rollout(mode, seed, steps)
    env = gymnasium.make(env_id)
    obs, _ = env.reset(seed=seed)
    lines = iter(expected)
    assert np.array_equal(obs, np.array(next(lines)["reset"], dtype=np.float32))
    n = env.action_space.shape[0]
    for t in range(steps):
        obs, reward, terminated, truncated, info = env.step(action(t, n))
        line = next(lines)
        assert np.array_equal(obs, np.array(line["obs"], dtype=np.float32)), f"step {t}"
        assert np.float32(reward) == np.float32(line["reward"]), f"step {t}: {reward} vs {line['reward']}"
        assert (terminated, truncated) == (line["terminated"], line["truncated"]), f"step {t}"
        assert set(info) >= {"r_distance", "distance_m", "interventions"}
        if terminated or truncated:
            obs, _ = env.reset()
            assert np.array_equal(obs, np.array(next(lines)["reset"], dtype=np.float32)), f"reset after step {t}"


def test_reset_with_a_seed_twice_gives_the_same_episode():
    env = gymnasium.make("quaid/Twin-v0")
    runs = []
    for _ in range(2):
        obs, _ = env.reset(seed=11)
        rollout = [obs]
        for t in range(60):
            rollout.append(env.step(action(t, env.action_space.shape[0]))[0])
        runs.append(np.stack(rollout))
    assert np.array_equal(runs[0], runs[1])
    obs, _ = env.reset(seed=12)
    assert not np.array_equal(obs, runs[0][0]) or not np.array_equal(env.step(action(0, 2))[0], runs[0][1])


def test_the_configuration_file_applies_and_bad_ones_are_named(tmp_path):
    short = tmp_path / "short.toml"
    short.write_text("[run]\nepisode_steps = 5\n")
    env = gymnasium.make("quaid/Twin-v0", config=short)
    env.reset(seed=0)
    truncated = [env.step(env.action_space.sample())[3] for _ in range(5)]
    assert truncated == [False] * 4 + [True]
    with pytest.raises(ValueError, match="nowhere.toml"):
        gymnasium.make("quaid/Twin-v0", config=tmp_path / "nowhere.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[run]\nepisode_stepz = 5\n")
    with pytest.raises(ValueError, match="episode_stepz"):
        gymnasium.make("quaid/Twin-v0", config=bad)
    with pytest.raises(ValueError, match="gait.*direct"):
        gymnasium.make("quaid/Twin-v0", mode="walk")


def test_a_non_finite_action_is_refused_before_it_reaches_a_servo():
    env = gymnasium.make("quaid/TwinDirect-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN: nothing was sent"):
        env.step(np.full(env.action_space.shape, np.nan, dtype=np.float32))


def test_rgb_array_renders_the_robot():
    env = gymnasium.make("quaid/Twin-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (300, 400, 3) and frame.dtype == np.uint8
    # The platform (unlit, exactly its colour) and the robot's orange body (lit) are in the picture.
    assert np.any(np.all(frame == [204, 204, 199], axis=-1))
    r, g, b = (frame[..., k].astype(int) for k in range(3))
    assert np.count_nonzero((r > 150) & (r > g + 40) & (g > b + 30)) > 200


def test_a_test_episode_sets_its_heading_from_the_current_yaw():
    env = gymnasium.make("quaid/Twin-v0")
    env.reset(seed=0)
    headings = []
    for offset in (0.0, 45.0):
        env.reset(options={"heading_offset_deg": offset})
        headings.append(env.unwrapped.heading_offset_deg())
    assert np.allclose(headings, [0.0, 45.0], atol=1e-9)
    with pytest.raises(ValueError, match="finite"):
        env.reset(options={"heading_offset_deg": float("inf")})


def test_several_twins_in_one_process_step_as_each_would_alone():
    envs = gymnasium.make_vec("quaid/Twin-v0", num_envs=2, vectorization_mode="sync")
    obs, _ = envs.reset(seed=5)
    alone = gymnasium.make("quaid/Twin-v0")
    first, _ = alone.reset(seed=6)
    assert obs.shape == (2, envs.single_observation_space.shape[0]) and np.array_equal(obs[1], first)
    for t in range(20):
        a = action(t, envs.single_action_space.shape[0])
        obs, reward, terminated, truncated, _ = envs.step(np.stack([a, a]))
        assert np.array_equal(obs[1], alone.step(a)[0]), f"step {t}"
