# The embedded default run of sm-launch and ./scripts/demo: the discrete world under MMT,
# a few minutes on a 2-core CPU. Override any key with --config FILE.yaml or a flag.
world: discrete          # discrete | arm | arm_rgb
exploration: MMT         # MTM | MM | MMT
seed: 0                  # run seed: the world, the explorer (seed + 1) and the learner derive from it
transitions: 200000      # valid transitions collected by the explorer
steps: 15000            # learner training steps (the paper: 2e6); the learning rate decays over all of them
nodes: [recorder, simulator, learner, evaluator, explorer]
parameters:              # per-node ROS parameters (see README, "Nodes")
  simulator:
    block_size: 100
    transitions_per_message: 100
  explorer:
    commands_per_message: 100
    window: 20
  learner:
    eval_every: 250
    warmup: 2000
    dim_h: 3
    batch_size: 100
  evaluator: {}
  recorder: {}
