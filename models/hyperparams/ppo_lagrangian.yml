# rl-zoo3 hyperparameters for PPO-Lagrangian (corridor_nmpc/ppo_lagrangian.py), through the
# wrapper that registers the algorithm with the zoo:
#   python -m corridor_nmpc.training --algo ppo_lagrangian --env CorridorTrackingRandom-v0 \
#       --gym-packages corridor_env --conf-file models/hyperparams/ppo_lagrangian.yml --seed 0 \
#       --eval-freq -1 --num-threads 1 --device cpu
# PPO's entry unchanged (models/hyperparams/ppo.yml), so the difference is the Lagrangian.
CorridorTrackingRandom-v0:
  n_envs: 2
  n_timesteps: !!float 1.5e6
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True, 'clip_obs': 10.0}"
  n_steps: 1024
  batch_size: 64
  gamma: 0.99
  gae_lambda: 0.95
  n_epochs: 10
  learning_rate: lin_3e-4
  target_kl: 0.02
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
  # Lagrangian: budget d = 5 samples outside the corridor per 631-sample episode (0.8 %; the
  # improved NMPC needs about 10 from the worst 0.10 m start, and the training starts are spread
  # over +-0.10 m); dual step lambda += 2e-4 * (mean episode cost - d) per rollout (2048 steps):
  # a random policy's ~600 costly samples raise lambda by ~0.12 per rollout, so lambda follows
  # the policy on a slower time scale (two-timescale dual ascent); lambda_max 20 bounds the
  # penalty at ~2.5x the log-cost reward at the wall (~8 per sample).
  cost_limit: 5.0
  lagrange_lr: 0.0002
  lagrange_init: 0.0
  lagrange_max: 20.0
  callback:
    - corridor_nmpc.training.ValidationCallback:
        eval_freq: 25000
        n_episodes: 10
    - corridor_nmpc.training.WallClockLimit:
        max_minutes: 50
