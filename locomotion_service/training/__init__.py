"""PPO training of the locomotion policy on CPU MuJoCo (issue 8): batched environments of the free robot
(env.py), rewards with a phase-based gait prior (rewards.py), PPO (ppo.py), and the loop with
checkpoints, bit-exact resume and export (train.py). Settings live in config.py."""
