# Paper section 5.4 / fig:emitter_results: objectives in imagination (RF-QD, circle arena r = 2 m).
# experiments/emitters.py sets imagination.emitter and the prioritisation per variant.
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
selection:
  constraint: gradient_contextual
  priority: novelty
