# The quickstart: a short RF-QD run sized for a 2-core CPU (a few minutes).
# Experiment configs sized for the GPU live in experiments/configs/.
seed: 0
world:
  backend: mujoco
arena:
  kind: circle
  radius: 2.0
loop:
  algorithm: rf_qd
  budget: 150
  random_init: 50
  retrain_every: 50
  run_dir: runs/quickstart
model:
  hidden_sizes: [128, 128]
  model_step: 5
  max_epochs: 30
  replay_capacity: 20000
imagination:
  batch_size: 128
  num_added: 50
  max_generations: 10
  candidate_capacity: 64
selection:
  constraint: gradient_contextual
  priority: novelty  # the paper's prioritisations by name: rfqd_jax/selection/prioritisations.py
