# lerobot-eval --config_path=configs/eval/dough.yaml
# The policy that configs/train/iql.yaml trains, on the Dent task of the simulated cell (env type `dough`,
# docs/tasks.md): eval_info.json, dough_metrics.json and videos with the goal line in output_dir.
# Another task: --env.task=cut (any of the 8). Another checkpoint: --policy.path=...; LeRobot 0.6.1's parser
# takes other --policy.<option> flags (e.g. --policy.device=cuda) only beside --policy.path, or here beside
# `path`.
policy:
  path: outputs/train/iql/checkpoints/last/pretrained_model
env:
  type: dough
  task: dent
eval:
  n_episodes: 3
  batch_size: 1
output_dir: outputs/eval/dent
