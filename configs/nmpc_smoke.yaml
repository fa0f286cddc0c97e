# tmpc bench nmpc --config configs/nmpc_smoke.yaml  (about a minute on 2 cores)
# A tiny run of every code path: small dataset, short training, two values of K.
name: nmpc_smoke
problem:
  horizon: 15
dataset:
  instances: 40
  obstacle_counts: [5, 10]
  seed: 0
model:
  epochs: 8
  d_model: 16
  feedforward: 32
obstacle_counts: [5, 20]
instances: 3
seed: 1000
