# The smoke reproduction CI runs (./reproduce.sh --smoke, outputs in runs/smoke): every
# stage and code path on tiny data, in a few minutes. Its numbers mean nothing.
mode: smoke
robots: [upkie, crazyflie, atlas]

protocols:
  closed_loop: {episode_steps: 20}
  iid: {}

data:
  n: {upkie: 400, crazyflie: 400, atlas: 400}
  seed: 0
  chunk_size: 200

train:
  seed: 0
  epochs: 3

inference:
  calls: 50
  repeats: 2

solvers:
  repeats: 1
  problems: [LIPMWALK0, WHLIPBAL0, WHLIPBAL1]

sweep:
  n_instances: 10
  repeats: 1
  warmup: 1
  split_seed: 0

closedloop:
  episodes: 1
  steps: 10
  seed: 7

accounting:
  protocols: [closed_loop]
  n_instances: 10
  repeats: 1
  warmup: 1
  split_seed: 0

step:
  protocols: [closed_loop, iid, closed_loop_switch]
  n_instances: 20
  repeats: 1
  warmup: 2
  switch_period: 0.5

nmpc:
  config: configs/nmpc_smoke.yaml
