"""RLlib's SAC (new API stack: RLModule, Learner, EnvRunners) on a Ray cluster, each env
runner stepping cells on the `battery-sim serve` of its own node.

    pip install "./client-py[ray]"
    ray start --head ...; ray start --address=HEAD:6379 ...    (see docs/cluster.md)
    python client-py/examples/train_sac_rllib.py --address HEAD:6379 --bin-dir target/release

The script starts a plant server on every node (as `python -m battery_sim.ray` does), trains
with `--env-runners` runners of one CPU each, the learner in this process, and stops the
servers at the end. Observations are scaled as the authors do, actions in [-1, 1]; the
networks are the paper's sizes. It prints each iteration's sampling and returns, then one
noise-free charge from the paper's validation start (3.6 V, 27 °C), saying plainly whether
it reached the SOC target.
"""

import argparse
import os
import sys
import uuid

import numpy as np
import ray
from ray import tune
from ray.rllib.algorithms.sac import SACConfig
from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

from battery_sim.ray import nodes
from battery_sim.ray.rllib import node_cell_env


def validation_charge(algo, run_id: str) -> dict:
    """One greedy episode from 3.6 V and 27 °C on this node's server."""
    import torch

    env = node_cell_env({"run_id": run_id, "ocv_v": 3.6, "temp_k": 300.15})
    module = algo.get_module()
    obs, _ = env.reset()
    total, info = 0.0, {}
    while True:
        with torch.no_grad():
            out = module.forward_inference({"obs": torch.as_tensor(obs[None])})
            dist = module.get_inference_action_dist_cls().from_logits(out["action_dist_inputs"])
            action = dist.to_deterministic().sample()[0].numpy()
        obs, reward, terminated, truncated, info = env.step(np.clip(action, -1.0, 1.0))
        total += float(reward)
        if terminated or truncated:
            break
    env.close()
    return {"return": total, "reached_target": bool(terminated and "fault" not in info),
            "time_min": info["episode_time_s"] / 60.0, "fault": info.get("fault")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--address", default="auto", help="Ray cluster: HEAD_IP:PORT, or auto")
    ap.add_argument("--env-runners", type=int, default=2, help="remote env runners, one CPU each")
    ap.add_argument("--iterations", type=int, default=40, help="algo.train() calls")
    ap.add_argument("--bin-dir", default=os.environ.get("BATTERY_SIM_BIN_DIR"),
                    help="directory with battery-sim on every node (default: $BATTERY_SIM_BIN_DIR, else PATH)")
    ap.add_argument("--socket-dir", help="where each node's server puts its Unix socket (default: /tmp)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    bin_dir = os.path.abspath(args.bin_dir) if args.bin_dir else None
    ray.init(address=args.address, namespace=nodes.NAMESPACE, logging_level="WARNING",
             runtime_env={"py_modules": [os.path.dirname(os.path.dirname(nodes.__file__))]})
    run_id = uuid.uuid4().hex[:8]
    servers = nodes.start_servers(run_id, [n for n in ray.nodes() if n["Alive"]], bin_dir, args.socket_dir)
    tune.register_env("battery_sim/node-cell", node_cell_env)
    try:
        config = (
            SACConfig()
            .api_stack(enable_rl_module_and_learner=True, enable_env_runner_and_connector_v2=True)
            .environment("battery_sim/node-cell", env_config={"run_id": run_id})
            .env_runners(num_env_runners=args.env_runners, num_cpus_per_env_runner=1,
                         rollout_fragment_length=16)
            .learners(num_learners=0)
            .training(
                gamma=0.99,
                actor_lr=1e-4,
                critic_lr=1e-3,
                train_batch_size_per_learner=64,
                num_steps_sampled_before_learning_starts=256,
                replay_buffer_config={"type": "PrioritizedEpisodeReplayBuffer", "capacity": 100_000},
            )
            .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[20, 20]))
            .debugging(seed=args.seed)
        )
        algo = config.build_algo()
        runner_nodes = algo.env_runner_group.foreach_env_runner(
            lambda r: nodes.node_label(ray.get_runtime_context().get_node_id()), local_env_runner=False)
        print(f"env runners on nodes: {sorted(runner_nodes)}", flush=True)
        for i in range(args.iterations):
            result = algo.train()
            runners = result["env_runners"]
            print(f"iteration {i + 1}: {runners['num_env_steps_sampled_lifetime']:.0f} env steps, "
                  f"mean episode return {runners.get('episode_return_mean', float('nan')):.2f}", flush=True)
        out = validation_charge(algo, run_id)
        algo.stop()
    finally:
        nodes.stop_servers(servers)
    if out["reached_target"]:
        print(f"validation charge: reached SOC 0.8 in {out['time_min']:.1f} min, return {out['return']:.2f}")
    else:
        why = f"fault: {out['fault']}" if out["fault"] else "hit the step cap"
        print(f"validation charge: did NOT reach the SOC target ({why}), return {out['return']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
