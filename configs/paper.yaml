# The full reproduction (./reproduce.sh): every number in results/, figures/ and paper/.
# Each section's keys are fields of the settings dataclass of the stage's command (tmpc COMMAND
# --help lists them; see tmpc/cli/reproduce.py and tmpc/cli/commands.py); the output paths are
# set by the reproduction. Changing a section reruns that stage and every stage that reads it.
mode: full
robots: [upkie, crazyflie, atlas]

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

nmpc:             # tmpc bench nmpc
  config: configs/nmpc.yaml
