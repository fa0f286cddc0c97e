# The full reproduction (./reproduce.sh): every number in results/, figures/ and paper/.
# Each section's keys are fields of the settings dataclass of the stage's command (tmpc COMMAND
# --help lists them; see tmpc/cli/reproduce.py and tmpc/cli/commands.py); the output paths are
# set by the reproduction. Changing a section reruns that stage and every stage that reads it.
mode: full
robots: [upkie, crazyflie, atlas]

# The two protocols, each with its own datasets (datasets/<protocol>/<robot>), models
# (models/<protocol>/<robot>), accuracy rows and sweep blocks. closed_loop is the paper's
# (θ visited by the MPC along episodes of episode_steps sampling periods from the robot's
# random initial states; split by episode) and the headline; iid draws θ from the robot's
# box (generalisation). Each entry holds `tmpc data` settings of that protocol.
protocols:
  closed_loop: {episode_steps: 50}
  iid: {}

data:             # tmpc data
  n: {upkie: 20000, crazyflie: 20000, atlas: 20000}
  seed: 0

train:            # tmpc train --model all (both transformers, five baselines, naive models)
  seed: 0

inference:        # tmpc bench inference
  calls: 2000

solvers:          # tmpc bench solvers (qpbenchmark's 62 MPC problems)
  repeats: 5

sweep:            # tmpc bench sweep (SweepConfig fields)
  n_instances: 500
  repeats: 3
  warmup: 10
  split_seed: 0

closedloop:       # tmpc bench closedloop
  episodes: 3
  steps: 100
  seed: 7

accounting:       # tmpc bench accounting (condensed and sparse forms, the oracle's ceiling)
  protocols: [closed_loop]
  n_instances: 100
  repeats: 3
  warmup: 10
  split_seed: 0

step:             # tmpc bench step (one certified MPC step per call, round-robin)
  protocols: [closed_loop, iid, closed_loop_switch]
  n_instances: 500
  repeats: 3
  warmup: 10
  seed: 0
  switch_period: 2.0

nmpc:             # tmpc bench nmpc
  config: configs/nmpc.yaml
