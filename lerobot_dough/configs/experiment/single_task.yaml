# `lerobot-dough experiment --preset=single_task`, or --config_path=configs/experiment/single_task.yaml.
# Single-task policies (thesis 8.1): per task, IQL on that task's practice episodes alone (src) and with their
# f_model copies (model1, the best augmentation of the committed study), 3 seeds each, evaluated on that task
# only next to the multi-task policies of the same variants and seeds (report.md: "Single-task policies").
# D_src, U_theta and f_model as in the study preset; 4000 IQL steps per run (the study: 10000) to fit 1 h.
# `settings` nest each stage's own config (lerobot_dough.experiment.settings.ExperimentSettings; their meaning:
# `lerobot-dough experiment --help`); override one on the command line with its path, e.g.
# --settings.train.steps=500.
preset: single_task
settings:
  # measured: 36 min 44 s on the 2-core CPU (docs/results/single_task): collect 158 s, U_theta 467 s, f_model
  # 110 s, pre-training 133 s, features 38 s, 54 IQL runs of 26-77 s on 2 workers about 900 s, the evaluations
  # 330 s
  expected_time: "about 37 min on 2 CPU cores (measured: 36 min 44 s)"
  variants: [src, model1]
  all_factor: 1
  seeds: [0, 1, 2]
  pretrain_on: src
  bc_steps: 0
  single_task_variants: [src, model1]
  collect:
    preset: thesis
    num_episodes: 100
    max_steps: 10
    practice_episodes: 360
    practice_max_steps: 20
  world_models:
    image_size: 64
    batch_size: 16
    diffusion_batch_size: 16
    dynamics_channels: 16
    diffusion_channels: 16
    steps_dynamics: 1000
    steps_diffusion: 0
    time_budget_s: 1200.0
  augment:
    k: 0
    reproject: none
  pretrain:
    epochs: 10
  # IQL on the cached features of the frozen encoder
  train:
    steps: 4000
    batch_size: 64
    eval_freq: 1000
    compile: true
    feature_views: 2
    policy:
      <<: !include shared/iql_cpu.yaml
      freeze_encoder: true
      encoder_downsample: 2
  evaluate:
    n_attempts: 3
    fidelity: fast
    # the locked test split (docs/tasks.md), as in the study preset; the 4000 steps were not tuned on any split
    split: test
