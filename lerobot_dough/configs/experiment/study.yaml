# `lerobot-dough experiment --preset=study`, or --config_path=configs/experiment/study.yaml.
# The thesis's question on a CPU, within 2 h on 2 cores: 100 game episodes and 360 practice episodes from the
# evaluation tasks' start states (45 per task; about 6000 source transitions, near the thesis's 7000), the
# variants of Table 5.1 up to factor 9 for crop and 3 for f_model (D_model9 does not fit in the time), 5 seeds
# each (3 left BC's interval wider than any difference measured), 3 attempts per task, and the two reference
# planners of docs/planning.md next to the policies.
# `settings` are the fields of lerobot_dough.experiment.pipeline.Preset (their meaning:
# `lerobot-dough experiment --help`); override one on the command line with --settings.<field>=<value>.
preset: study
settings:
  expected_time: "about 100 min on 2 CPU cores (docs/results/study: 102 min 48 s)"
  device: cpu
  collect_preset: thesis
  collect_episodes: 100
  collect_max_steps: 10
  practice_episodes: 360
  practice_max_steps: 20
  variants: [src, crop1, crop3, crop9, model1, model3, all]
  all_factor: 3
  # a 64 px U_theta, 1000 steps (859 s in docs/results/study: 500 one-step steps at about 0.4 s, then 500
  # unrolled ones at about 1.3 s); f_model without re-projection (K = 0). The steps, not the time budget,
  # end the run and drive its schedules, so D_model is the same from run to run; the budget only stops a
  # slower machine.
  world_model_steps: 1000
  diffusion_steps: 0
  world_model_image_size: 64
  world_model_batch: 16
  world_model_time_budget_s: 1200.0
  world_model_channels: 16
  diffusion_channels: 16
  model_k: 0
  model_reproject: none
  pretrain_epochs: 10
  pretrain_on: src
  frozen_encoder: true
  encoder_downsample: 2
  feature_views: 2
  # 10k IQL steps. 15k lift the last state (iql_model1 on the study before's data, 5 paired seeds: +1.003
  # against +0.605; best state +1.480 against +1.418) but add about 14 min (IQL and BC took 28 of the 97): too
  # close to the 2 h on a machine a fifth slower.
  iql_steps: 10000
  iql_batch: 64
  iql_eval_freq: 2500
  iql_compile: true
  # The CPU presets' IQL settings (the same in quick.yaml; why: the comment there).
  iql_options:
    relative_rewards: true
    reward_scale: 30.0
    discount: 0.9
    encoder_feature_dim: 64
    relief_input: true
    optimizer_lr: 0.001
    optimizer_lr_schedule: cosine
    deadband: 0.02
  bc_steps: 10000
  seeds: [0, 1, 2, 3, 4]
  n_attempts: 3
  eval_fidelity: fast
  # the simulator oracle (ceiling) and the world-model planner on this run's U_theta, at their default budgets
  planners: [oracle, wm_mpc]
