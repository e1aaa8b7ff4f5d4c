# lerobot-train --config_path=configs/train/iql.yaml
# Goal-conditioned image IQL (--policy.type=iql, docs/policy.md) with the thesis's settings, on the dataset
# that the README's collect command writes. Any key can be changed on the command line after --config_path,
# e.g. --dataset.root=... --steps=1000000 (the thesis's length) --policy.device=cuda.
dataset:
  repo_id: local/dough_src
  root: outputs/data/dough_src
policy:
  type: iql
  push_to_hub: false
  # IQL (thesis 2.3, 5.3): expectile 0.9, AWR inverse temperature 5, discount 0.99; the target critics move
  # at rate 0.005 (the thesis's alpha was 5e-5)
  expectile: 0.9
  beta: 5.0
  discount: 0.99
  target_update_rate: 0.005
  # the goal-conditioned encoder's features (thesis: 16)
  encoder_feature_dim: 16
  # rewards as stored, IoU(s_{t+1}); relative_rewards: true trains on IoU changes (thesis 5.1.3)
  relative_rewards: false
  reward_scale: 1.0
output_dir: outputs/train/iql
steps: 20000
batch_size: 64
# DataLoader worker processes (lerobot-train's default is 4): one decodes the next batches on the second core
# of a 2-core CPU while the training step uses the first; raise it on a GPU machine (e.g. --num_workers=8)
num_workers: 1
save_freq: 5000
log_freq: 200
wandb:
  enable: false
