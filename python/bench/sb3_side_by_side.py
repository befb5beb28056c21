"""SB3 TD3 on quaid/Twin-v0 and `quaid train` on the same configuration and budget: steps/s,
updates/s, and what each policy reaches in test episodes (0°, +45°, −45° from the yaw, three
rounds on a twin of seed 1000, no exploration) — a markdown table. Run through
sb3_side_by_side.sh, which installs what this needs."""

import argparse
import json
import subprocess
import tempfile
import time
import tomllib
from pathlib import Path

import gymnasium
import numpy as np
from stable_baselines3 import TD3
from stable_baselines3.common.noise import NormalActionNoise

import quaid  # noqa: F401  (registers the environments)

OFFSETS = (0.0, 45.0, -45.0)


def evaluate(env, act, rounds=3, seed=1000):
    """Test episodes as `quaid eval --seed 1000` runs them: distance along the heading (m, summed)
    and |yaw error| (°, the episode's mean), averaged over rounds × offsets."""
    env.reset(seed=seed)
    distance, yaw = [], []
    for _ in range(rounds):
        for offset in OFFSETS:
            obs, _ = env.reset(options={"heading_offset_deg": offset})
            d, y, n = 0.0, 0.0, 0
            while True:
                obs, _, terminated, truncated, info = env.step(act(obs))
                d, y, n = d + info["distance_m"], y + info["yaw_error_abs_rad"], n + 1
                if terminated or truncated:
                    break
            distance.append(d)
            yaw.append(np.degrees(y / n))
    return float(np.mean(distance)), float(np.mean(yaw))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quaid", required=True)
    ap.add_argument("--steps", type=int, default=30000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp())
    cfg_path = work / "train.toml"
    cfg_path.write_text("[run]\nselection_rounds = 0\n")

    # quaid train (R-TD3: the GRU encoder, steering exploration; the sync schedule).
    run = work / "quaid-run"
    subprocess.run([args.quaid, "train", "--quiet", "--config", str(cfg_path), "--steps", str(args.steps), "--seed", str(args.seed), "--out", str(run)], check=True, stdout=subprocess.DEVNULL)
    summary = json.loads((run / "summary.json").read_text())
    cfg = tomllib.loads((run / "config.toml").read_text())
    evals = {}
    for which in ("latest", "best"):
        out = run / f"eval-{which}.json"
        subprocess.run([args.quaid, "eval", "--checkpoint", str(run / "checkpoints" / which), "--episodes", "3", "--seed", "1000", "--json", str(out)], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        mean = json.loads(out.read_text())["mean"]["metrics"]
        evals[which] = (mean["distance_m"], np.degrees(mean["yaw_error_abs_rad"]))

    # SB3 TD3 with quaid's hyperparameters (plain TD3 on the observation: no encoder, no
    # steering noise).
    td3, run_cfg = cfg["td3"], cfg["run"]
    env = gymnasium.make("quaid/Twin-v0", config=run / "config.toml")
    env.reset(seed=args.seed)
    n = env.action_space.shape[0]
    model = TD3(
        "MlpPolicy", env, learning_rate=td3["actor_lr"], buffer_size=run_cfg["replay_capacity"], learning_starts=run_cfg["warmup_steps"],
        batch_size=td3["batch_size"], tau=td3["tau"], gamma=td3["gamma"], train_freq=1, gradient_steps=1, policy_delay=td3["policy_delay"],
        target_policy_noise=td3["policy_noise"], target_noise_clip=td3["noise_clip"],
        action_noise=NormalActionNoise(np.zeros(n), np.full(n, run_cfg["exploration_noise"])),
        policy_kwargs={"net_arch": list(td3["hidden"])}, seed=args.seed, device="cpu", verbose=0,
    )
    began = time.perf_counter()
    model.learn(total_timesteps=args.steps)
    wall = time.perf_counter() - began
    sb3_updates = max(args.steps - run_cfg["warmup_steps"], 0)
    sb3_eval = evaluate(gymnasium.make("quaid/Twin-v0", config=run / "config.toml"), lambda o: model.predict(o, deterministic=True)[0])

    q_wall = summary["wall_s"]
    print(f"| trainer | steps | updates | wall (s) | steps/s | updates/s | eval of the last policy (m, °) | eval of the best test round's (m, °) |")
    print("|---|---|---|---|---|---|---|---|")
    print(f"| quaid train (R-TD3) | {summary['steps']} | {summary['updates']} | {q_wall:.0f} | {summary['steps'] / q_wall:.0f} | {summary['updates'] / q_wall:.0f} | {evals['latest'][0]:.2f}, {evals['latest'][1]:.1f} | {evals['best'][0]:.2f}, {evals['best'][1]:.1f} |")
    print(f"| SB3 TD3 on quaid/Twin-v0 | {args.steps} | {sb3_updates} | {wall:.0f} | {args.steps / wall:.0f} | {sb3_updates / wall:.0f} | {sb3_eval[0]:.2f}, {sb3_eval[1]:.1f} | (SB3 keeps no test rounds) |")
    print(f"\nsteps/s ratio quaid / SB3: {summary['steps'] / q_wall / (args.steps / wall):.2f}; updates/s ratio: {summary['updates'] / q_wall / max(sb3_updates / wall, 1e-9):.2f}")


if __name__ == "__main__":
    main()
