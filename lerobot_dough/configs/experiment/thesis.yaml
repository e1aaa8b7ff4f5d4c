# `lerobot-dough experiment --preset=thesis`, or --config_path=configs/experiment/thesis.yaml.
# The thesis's sizes: 7250 source transitions, factors 1/3/9, 1M IQL steps. Meant for a GPU machine.
# `settings` are the fields of lerobot_dough.experiment.pipeline.Preset (their meaning:
# `lerobot-dough experiment --help`); a field left out keeps the Preset's default. Override one with
# --settings.<field>=<value>.
preset: thesis
settings:
  expected_time: "unmeasured; for a GPU machine (eight 1M-step IQL runs dominate)"
  device: cuda
  collect_preset: thesis
  variants: [src, crop1, crop3, crop9, model1, model3, model9, all]
  all_factor: 9
  world_model_steps: 193000
  diffusion_steps: 50000
  world_model_channels: 36
  diffusion_channels: 26
  pretrain_epochs: 250
  iql_steps: 1000000
  iql_eval_freq: 5000
  act_steps: 100000
  n_attempts: 3
