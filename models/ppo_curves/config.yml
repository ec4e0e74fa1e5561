!!python/object/apply:collections.OrderedDict
- - - batch_size
    - 64
  - - callback
    - - corridor_nmpc.training.ValidationCallback:
          eval_freq: 25000
          n_episodes: 10
      - corridor_nmpc.training.WallClockLimit:
          max_minutes: 30
  - - clip_range
    - 0.2
  - - ent_coef
    - 0.0
  - - gae_lambda
    - 0.95
  - - gamma
    - 0.99
  - - learning_rate
    - lin_3e-4
  - - max_grad_norm
    - 0.5
  - - n_envs
    - 2
  - - n_epochs
    - 10
  - - n_steps
    - 1024
  - - n_timesteps
    - 1000000.0
  - - normalize
    - '{''norm_obs'': True, ''norm_reward'': True, ''clip_obs'': 10.0}'
  - - policy
    - MlpPolicy
  - - policy_kwargs
    - dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))
  - - target_kl
    - 0.02
  - - vf_coef
    - 0.5
