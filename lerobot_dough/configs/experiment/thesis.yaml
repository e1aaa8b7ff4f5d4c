# `lerobot-dough experiment --preset=thesis`, or --config_path=configs/experiment/thesis.yaml.
# The thesis's sizes: 7250 source transitions, factors 1/3/9, 1M IQL steps. Meant for a GPU machine.
# `settings` nest each stage's own config (lerobot_dough.experiment.settings.ExperimentSettings; their meaning:
# `lerobot-dough experiment --help`); a field left out keeps its config's default. Override one with its path,
# e.g. --settings.train.steps=500.
preset: thesis
settings:
  expected_time: "unmeasured; for a GPU machine (eight 1M-step IQL runs dominate)"
  variants: [src, crop1, crop3, crop9, model1, model3, model9, all]
  all_factor: 9
  act_steps: 100000
  collect:
    preset: thesis
  world_models:
    batch_size: 32
    diffusion_batch_size: 32
    steps_dynamics: 193000
    steps_diffusion: 50000
  pretrain:
    epochs: 250
  train:
    steps: 1000000
    eval_freq: 5000
    policy:
      device: cuda
  evaluate:
    n_attempts: 3
    # the locked test split (docs/tasks.md): its own start-state seeds (from 5000000) and held-out variants,
    # never used to choose a setting; every tuned choice (shared/iql_cpu.yaml, the practice episodes' two-move
    # carries) was chosen on the dev split's practised tasks (seeds from 1000000)
    split: test
