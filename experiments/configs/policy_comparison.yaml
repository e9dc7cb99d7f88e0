# Paper section 5.2 / fig:policy_comparison: every constraint x prioritisation on the circle arena.
# experiments/policy_comparison.py sets selection.constraint and selection.priority per variant.
world:
  backend: mujoco
arena:
  kind: circle
  radius: 2.0
  reset_margin: 0.5
loop:
  algorithm: rf_qd
  budget: 10000
  random_init: 100
  retrain_every: 500
  checkpoint_every: 1000
model:
  ensemble_size: 4
  hidden_sizes: [500, 500]
  model_step: 5  # chosen by benchmarks/model_step.py (benchmarks/README.md)
imagination:
  batch_size: 200
  num_added: 100
  max_generations: 100
  candidate_capacity: 512
