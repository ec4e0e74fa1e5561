# rl-zoo3 hyperparameters for PPO-Lagrangian (corridor_nmpc.ppo_lagrangian) on the corridor training distribution (python -m corridor_nmpc.training
# --algo ppo_lagrangian --env CorridorTrackingRandom-v0 --gym-packages corridor_env --conf-file this_file).
# The PPO entry's hyperparameters (identical, so the difference is the Lagrangian). PPO's: the zoo's continuous-control PPO conventions (Pendulum/BipedalWalker entries: VecNormalize
# on observations and rewards, 10 epochs, GAE 0.95, clip 0.2), gamma 0.99 (a 2 s horizon at dt = 0.05 s);
# log_std_init -1 (the zoo's MuJoCo entries use -2) because full-scale random torques throw the robot
# metres off the path within a second. n_timesteps is an upper bound: WallClockLimit stops training.
CorridorTrackingRandom-v0:
  n_envs: 2
  n_timesteps: !!float 4e6
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True, 'clip_obs': 10.0}"
  n_steps: 1024
  batch_size: 64
  gamma: 0.99
  gae_lambda: 0.95
  n_epochs: 10
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
  # Lagrangian (see corridor_nmpc/ppo_lagrangian.py): budget 5 samples outside the corridor per
  # 631-sample episode (0.8 %), dual step 0.0002 per rollout and unit of excess episode cost.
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
