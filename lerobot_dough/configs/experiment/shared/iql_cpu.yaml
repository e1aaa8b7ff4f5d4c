# The CPU presets' IQL policy (quick.yaml and study.yaml include it): relative rewards (IoU changes, thesis
# 5.1.3) scaled so that advantages of a few hundredths of IoU weigh in the AWR loss, and a horizon-sized discount
# (episodes are 4-10 steps). The frozen encoder gives 64 features, not the thesis's 16, and the heads also read
# the dough's relief from the image, with Adam at 1e-3 rather than LeRobot's 3e-4; the policies (BC too) execute
# relative steps under 0.02 as none (IQLConfig.deadband). Why each: docs/results. The learning rate, its cosine
# schedule and the deadband were chosen over study runs on the dev split's practised tasks (evaluation seeds from
# 1000000, the 8 exact start states); the presets report the locked test split (docs/tasks.md, "Splits").
device: cpu
relative_rewards: true
reward_scale: 30.0
discount: 0.9
encoder_feature_dim: 64
relief_input: true
optimizer_lr: 0.001
optimizer_lr_schedule: cosine
deadband: 0.02
