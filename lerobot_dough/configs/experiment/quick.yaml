# `lerobot-dough experiment --preset=quick` (what `make demo` runs)
# or --config_path=configs/experiment/quick.yaml.
# Every stage runs and the policies learn, at sizes that fit 15 minutes on a 2-core CPU machine.
# `settings` nest each stage's own config (lerobot_dough.experiment.settings.ExperimentSettings; their meaning:
# `lerobot-dough experiment --help`); override one on the command line with its path, e.g.
# --settings.train.steps=500.
preset: quick
settings:
  expected_time: "about 7 min on 2 CPU cores"
  # D_src, D_crop1, D_model1 and D_all (factor 1)
  variants: [src, crop1, model1, all]
  all_factor: 1
  seeds: [0]
  # one encoder, pre-trained on D_src's training episodes
  pretrain_on: src
  bc_steps: 3000
  # D_src: 100 scripted game episodes of up to 8 steps, 96 practice episodes of up to 12
  collect:
    preset: quick
    num_episodes: 100
    max_steps: 8
    practice_episodes: 96
    practice_max_steps: 12
  # tiny 64 px U-Nets
  world_models:
    image_size: 64
    batch_size: 8
    diffusion_batch_size: 8
    dynamics_channels: 8
    diffusion_channels: 8
    steps_dynamics: 40
    steps_diffusion: 40
  # f_model without re-projection
  augment:
    k: 0
    reproject: none
  pretrain:
    epochs: 3
  # IQL on the cached features of the frozen encoder
  train:
    steps: 3000
    batch_size: 64
    eval_freq: 1000
    feature_views: 2
    policy:
      <<: !include shared/iql_cpu.yaml
      freeze_encoder: true
      encoder_downsample: 2
  # one attempt per task on the fast-fidelity cell
  evaluate:
    n_attempts: 1
    fidelity: fast
    seed: 1000000
