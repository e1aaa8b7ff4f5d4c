# `lerobot-dough experiment --preset=quick` (what `make demo` runs)
# or --config_path=configs/experiment/quick.yaml.
# Every stage runs and the policies learn, at sizes that fit 15 minutes on a 2-core CPU machine.
# `settings` nest each stage's own config (lerobot_dough.experiment.settings.ExperimentSettings; their meaning:
# `lerobot-dough experiment --help`); override one on the command line with its path, e.g.
# --settings.train.steps=500.
preset: quick
settings:
  # measured: 8 min 19 s on the 2-core CPU, nothing else heavy running (docs/results/quick: the game-only row,
  # the held-out variants and one correction round included)
  expected_time: "about 8 min on 2 CPU cores (measured: 8 min 19 s)"
  # D_src, D_crop1, D_model1 and D_all (factor 1)
  variants: [src, crop1, model1, all]
  all_factor: 1
  seeds: [0]
  # one encoder, pre-trained on D_src's training episodes
  pretrain_on: src
  bc_steps: 3000
  # the thesis's own data: IQL and BC on D_src's game sessions alone (iql_game, bc_game), their encoder
  # pre-trained on those episodes only
  game_only: true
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
  # one attempt per task on the fast-fidelity cell, both task sets (practised and held-out)
  evaluate:
    n_attempts: 1
    fidelity: fast
    # the locked test split (docs/tasks.md): its own start-state seeds (from 5000000) and held-out variants,
    # never used to choose a setting; every tuned choice (shared/iql_cpu.yaml, the practice episodes' two-move
    # carries) was chosen on the dev split's practised tasks (seeds from 1000000)
    split: test
  # one correction round (docs/rounds.md): 8 practice episodes per seed chain, the scripted player corrects;
  # the more-data control next to it
  rounds:
    k: 1
    episodes: 8
