# `lerobot-dough experiment --preset=quick` (what `make demo` runs)
# or --config_path=configs/experiment/quick.yaml.
# Every stage runs and the policies learn, at sizes that fit 15 minutes on a 2-core CPU machine.
# `settings` are the fields of lerobot_dough.experiment.pipeline.Preset (their meaning:
# `lerobot-dough experiment --help`); override one on the command line with --settings.<field>=<value>.
preset: quick
settings:
  expected_time: "about 7 min on 2 CPU cores (docs/results/quick: 6 min 40 s)"
  device: cpu
  # D_src: 100 scripted game episodes of up to 8 steps, 96 practice episodes of up to 12
  collect_preset: quick
  collect_episodes: 100
  collect_max_steps: 8
  practice_episodes: 96
  practice_max_steps: 12
  # D_src, D_crop1, D_model1 and D_all (factor 1)
  variants: [src, crop1, model1, all]
  all_factor: 1
  # tiny 64 px U-Nets; f_model without re-projection
  world_model_steps: 40
  diffusion_steps: 40
  world_model_image_size: 64
  world_model_batch: 8
  world_model_channels: 8
  diffusion_channels: 8
  model_k: 0
  model_reproject: none
  # one encoder, pre-trained on D_src's training episodes, frozen; IQL on its cached features
  pretrain_epochs: 3
  pretrain_on: src
  frozen_encoder: true
  encoder_downsample: 2
  feature_views: 2
  iql_steps: 3000
  iql_batch: 64
  iql_eval_freq: 1000
  # The CPU presets' IQL settings (the same in study.yaml): relative rewards (IoU changes, thesis 5.1.3)
  # scaled so that advantages of a few hundredths of IoU weigh in the AWR loss, and a horizon-sized discount
  # (episodes are 4-10 steps). The frozen encoder gives 64 features, not the thesis's 16, and the heads also
  # read the dough's relief from the image, with Adam at 1e-3 rather than LeRobot's 3e-4; the policies
  # (BC too) execute relative steps under 0.02 as none (IQLConfig.deadband); docs/results/README.md has the
  # measurements behind all four.
  iql_options:
    relative_rewards: true
    reward_scale: 30.0
    discount: 0.9
    encoder_feature_dim: 64
    relief_input: true
    optimizer_lr: 0.001
    optimizer_lr_schedule: cosine
    deadband: 0.02
  bc_steps: 3000
  seeds: [0]
  # one attempt per task on the fast-fidelity cell
  n_attempts: 1
  eval_fidelity: fast
