# lerobot-train --config_path=configs/train/iql.yaml
# Goal-conditioned image IQL (--policy.type=iql, docs/policy.md) with the thesis's settings, which are IQLConfig's
# defaults (expectile 0.9, AWR inverse temperature 5, discount 0.99, 16 encoder features, rewards as stored; see
# `lerobot-train --policy.type=iql --help`), on the dataset that the README's collect command writes. Any key can
# be changed on the command line after --config_path, e.g. --dataset.root=... --steps=1000000 (the thesis's
# length) --policy.device=cuda --policy.relative_rewards=true (IoU changes as rewards, thesis 5.1.3).
dataset:
  repo_id: local/dough_src
  root: outputs/data/dough_src
policy:
  type: iql
  push_to_hub: false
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
