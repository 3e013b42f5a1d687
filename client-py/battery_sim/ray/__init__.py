"""The study on a Ray cluster: `ddpg-agent` trials as Ray Tune trials, one plant server per node.

    pip install "./client-py[ray]"
    python -m battery_sim.ray study --address HEAD:6379 --seeds 3 --out runs/cluster-study

Each node runs its own `battery-sim serve` on a Unix socket (`PlantServer`, an actor pinned
to the node), started before the trials and stopped after them; every trial runs
`ddpg-agent trial` against the server of the node it landed on, and ships its run
directories back to the driver, which writes `trials.csv`, `timing.json` and the study's
report beside them. See docs/cluster.md.
"""
