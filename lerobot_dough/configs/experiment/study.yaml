# `lerobot-dough experiment --preset=study`, or --config_path=configs/experiment/study.yaml.
# The thesis's question on a CPU (meant to fit 2 h on 2 cores; see expected_time): 100 game episodes and 360
# practice episodes from the evaluation tasks' start states (45 per task; about 6000 source transitions, near the thesis's 7000), the
# variants of Table 5.1 up to factor 9 for crop and 3 for f_model, 5 seeds each, 3 attempts per task, and the
# two reference planners of docs/planning.md next to the policies.
# `settings` nest each stage's own config (lerobot_dough.experiment.settings.ExperimentSettings; their meaning:
# `lerobot-dough experiment --help`); override one on the command line with its path, e.g.
# --settings.train.steps=500.
preset: study
settings:
  # 1 h 56 min measured at 6717924 (docs/results/study): data stages 2160 s, 50 IQL / BC runs of 61-101 s on 2
  # workers 33 min, three rounds (plays, controls, 25 runs) 27 min, the evaluation of both task sets 1162 s. The
  # oracle on the held-out variants (about 14 min) and the world-model planner (about 6 min) are left to
  # `lerobot-dough evaluate` (docs/planning.md): the held-out ceiling is the scripted reference.
  expected_time: "about 2 h on 2 CPU cores (measured: 1 h 56 min 21 s)"
  variants: [src, crop1, crop3, crop9, model1, model3, all]
  all_factor: 3
  seeds: [0, 1, 2, 3, 4]
  pretrain_on: src
  bc_steps: 10000
  # the thesis's own data: IQL and BC on D_src's game sessions alone (iql_game, bc_game), their encoder
  # pre-trained on those episodes only
  game_only: true
  # the simulator oracle (ceiling) at its default budget, on the practised tasks
  planners: [oracle]
  # the held-out variants: one attempt each (4 per task); their ceiling is the scripted reference (the oracle's
  # decisions cost seconds; `lerobot-dough evaluate --task_set=heldout --split=test --policies='[oracle=oracle]'`
  # gives it)
  heldout_attempts: 1
  heldout_planners: []
  collect:
    preset: thesis
    num_episodes: 100
    max_steps: 10
    practice_episodes: 360
    practice_max_steps: 20
  # a 64 px U_theta (no U_psi: f_model without re-projection). The steps, not the time budget, end the run and
  # drive its schedules, so D_model is the same from run to run; the budget only stops a slower machine.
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
    steps: 10000
    batch_size: 64
    eval_freq: 2500
    compile: true
    feature_views: 2
    policy:
      <<: !include shared/iql_cpu.yaml
      freeze_encoder: true
      encoder_downsample: 2
  evaluate:
    n_attempts: 3
    fidelity: fast
    # the locked test split (docs/tasks.md): its own start-state seeds (from 5000000) and held-out variants,
    # never used to choose a setting; every tuned choice (shared/iql_cpu.yaml, the practice episodes' two-move
    # carries) was chosen on the dev split's practised tasks (seeds from 1000000)
    split: test
  # three correction rounds (docs/rounds.md): 24 practice episodes per round and seed chain (about 10 % of
  # D_src's transitions each), the scripted player corrects; the more-data control next to them
  rounds:
    k: 3
    episodes: 24
    # BC and the control retrained at round 3 only (on all three rounds' data): the round table's per-round
    # rows are IQL's; saves 20 runs and their evaluation (about 20 min, estimated)
    baselines: last
    # the rounds' policies on the practised tasks only (the round table's), not on the held-out variants
    heldout: false
