# tmpc bench nmpc --config configs/nmpc.yaml   (part of ./reproduce.sh; ~5-10 min on 2 cores)
# Unicycle NMPC among K circular obstacles: full IPOPT vs exact reach pruning vs learned
# removal (transformer over obstacle tokens) vs learned removal + per-stage log-sum-exp merge.
name: nmpc
problem:
  horizon: 20            # stages N
  sampling_period: 0.1   # s
  max_speed: 2.0         # m/s
  max_accel: 2.0         # m/s^2
  max_turn_rate: 2.0     # rad/s
  position_weight: 1.0   # 1/m^2
  terminal_weight: 10.0  # 1/m^2
  accel_weight: 0.1
  turn_rate_weight: 0.1
  safety_margin: 0.1     # m, added to every radius
  beta: 20.0             # 1/m^2, log-sum-exp sharpness
  tolerances: nlp        # tmpc.qp.certificate.PROFILES entry for verification (IPOPT answers)
  ipopt: {tol: 1.0e-8, max_iter: 300}
scenario:
  goal_distance: [3.0, 6.0]
  path_obstacles: 3
  obstacle_density: 0.25  # obstacles per m^2: the map grows with K
  radius: [0.2, 0.6]
dataset:
  instances: 400
  obstacle_counts: [10, 25, 50, 100]
  seed: 0
model:
  d_model: 32
  heads: 4
  layers: 2
  feedforward: 64
  epochs: 40
  threshold: 0.2
  seed: 0
pipeline:
  max_repair_rounds: 3
  repair_margin: 0.1      # m^2
obstacle_counts: [10, 50, 100, 200, 400]
instances: 25
methods: [full, reach, learned, learned+lse, learned+lse-torch, lse-all, lse-all-torch]
devices: [cpu, cuda]
seed: 1000
