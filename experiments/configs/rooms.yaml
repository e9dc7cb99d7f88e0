# Paper section 5.3 / fig:environments, fig:advanced_qd_scores: a closed 4 x 4 m room with columns.
# experiments/rooms.py sets arena.num_columns and the algorithm per variant.
world:
  backend: mujoco
arena:
  kind: room
  room_size: 4.0
  column_radius: 0.15
  column_clearance: 0.4
  # safety margin: distances are measured from the torso centre, the feet reach ~0.28 m from it
  beta: 0.3
loop:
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
  # the paper's safety-focused configuration: minimal constraint, safety and low disagreement equally weighted
  constraint: minimal
  priority: safety_low_disagreement
