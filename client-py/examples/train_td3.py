"""Train TD3 (Stable-Baselines3) on 16 cells of one pack, then charge from the paper's
validation start (3.6 V, 27 °C) without noise.

    pip install "./client-py[examples]"
    battery-sim serve &   python client-py/examples/train_td3.py

The settings follow what learns in the Rust agent: the authors' observation scaling
(`battery_sim.sb3.PackVecEnv`), actions in [-1, 1] mapped onto the pack's current range,
the paper's network sizes (actor 20-20, critic 100-75), gamma 0.99, Gaussian exploration
N(0, 0.1), and one gradient step per transition collected. With the defaults it ends
within 1.2x of the model-based governor (20.0 min from this start at 60 s steps:
`ddpg-agent baseline governor`); see the README for what was measured.

`--lithium-loss-weight-per-ah=W` (with the `=`: W is negative) trains on cells that age instead: SEI growth and lithium
plating on, the plant cycling each cell between episodes, and W times each step's lithium
loss in the reward (docs/ageing.md, "In the plant").
"""

import argparse
import time

import numpy as np

from battery_sim.sb3 import PackVecEnv


def charge_once(model, address: str) -> dict:
    """One noise-free episode from 3.6 V, 27 °C; returns its outcome."""
    env = PackVecEnv(1, address, ocv_v=3.6, temp_k=300.15)
    obs = env.reset()
    total, steps = 0.0, 0
    while True:
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, done, info = env.step(action)
        total, steps = total + float(reward[0]), steps + 1
        if done[0]:
            break
    env.close()
    last = info[0]
    return {
        "return": total,
        "steps": steps,
        "reached_target": not last.get("TimeLimit.truncated", False) and "fault" not in last,
        "time_min": last["episode_time_s"] / 60.0,
        "fault": last.get("fault"),
    }


def main():
    from stable_baselines3 import TD3
    from stable_baselines3.common.noise import NormalActionNoise

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--address", default="127.0.0.1:50051", help="plant server host:port")
    ap.add_argument("--timesteps", type=int, default=48_000, help="transitions to collect (all cells together)")
    ap.add_argument("--cells", type=int, default=16, help="cells of the pack, each its own episode")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--target-noise", type=float, default=0.05, help="TD3 target policy smoothing std")
    ap.add_argument("--policy-delay", type=int, default=1, help="critic updates per actor update")
    ap.add_argument("--lithium-loss-weight-per-ah", type=float, default=None,
                    help="train on cells that age (SEI and plating; the plant cycles each cell between "
                         "episodes) with this reward per A h of lithium a step takes (<= 0; docs/ageing.md)")
    ap.add_argument("--acceleration", type=float, default=1.0,
                    help="with --lithium-loss-weight-per-ah: multiplier on the side reactions' rates")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)  # tiny networks: more threads only contend with the server
    lifetime = {}
    if args.lithium_loss_weight_per_ah is not None:
        lifetime = dict(
            degradation={"sei": "reaction-limited", "plating": "partially-reversible",
                         "acceleration": args.acceleration, "on_reset": "cycle"},
            lithium_loss_weight_per_ah=args.lithium_loss_weight_per_ah,
        )
    env = PackVecEnv(args.cells, args.address, seed=args.seed, **lifetime)
    model = TD3(
        "MlpPolicy",
        env,
        learning_rate=1e-3,
        buffer_size=100_000,
        learning_starts=1_000,
        batch_size=64,
        gamma=0.99,
        train_freq=1,
        gradient_steps=-1,  # one gradient step per transition collected, as in the paper
        action_noise=NormalActionNoise(np.zeros(1), 0.1 * np.ones(1)),
        # TD3's target smoothing averages Q over +-0.2 of the action range (10 % of the
        # current) around the policy; next to the 4.2 V edge, where penalties are steep,
        # that makes the critic pessimistic and the charge slow. Keep it narrow.
        target_policy_noise=args.target_noise,
        target_noise_clip=2.5 * args.target_noise,
        policy_delay=args.policy_delay,
        policy_kwargs={"net_arch": {"pi": [20, 20], "qf": [100, 75]}},
        seed=args.seed,
        verbose=0,
    )
    started = time.monotonic()
    model.learn(total_timesteps=args.timesteps, progress_bar=False, log_interval=None)
    wall_s = time.monotonic() - started
    env.close()
    out = charge_once(model, args.address)
    if out["reached_target"]:
        print(f"validation charge: reached SOC 0.8 in {out['time_min']:.1f} min, return {out['return']:.2f} "
              f"(trained {args.timesteps} transitions in {wall_s:.0f} s)")
    else:
        why = f"fault: {out['fault']}" if out["fault"] else f"hit the step cap after {out['steps']} steps"
        print(f"validation charge: did NOT reach the SOC target ({why}), return {out['return']:.2f} "
              f"(trained {args.timesteps} transitions in {wall_s:.0f} s)")


if __name__ == "__main__":
    main()
