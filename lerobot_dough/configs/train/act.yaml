# lerobot-train --config_path=configs/train/act.yaml
# The experiment's ACT baseline (docs/experiment.md): stock ACT on the dataset that the README's collect
# command writes, at the sizes `lerobot-dough experiment` trains it with (this file is what its `act` stage
# reads). ACT sees the image and the state, not the goal (it has no input for one).
dataset:
  repo_id: local/dough_src
  root: outputs/data/dough_src
policy:
  type: act
  push_to_hub: false
  # one action per step, as the dough cell takes them; a small transformer without the VAE
  chunk_size: 1
  n_action_steps: 1
  dim_model: 128
  dim_feedforward: 512
  n_encoder_layers: 2
  use_vae: false
  # the ResNet-18 backbone starts from random weights: nothing is downloaded
  pretrained_backbone_weights: null
output_dir: outputs/train/act
steps: 100000
batch_size: 16
save_freq: 20000
log_freq: 200
wandb:
  enable: false
