!!python/object/apply:collections.OrderedDict
- - - batch_size
    - 64
  - - callback
    - - corridor_nmpc.training.ValidationCallback:
          eval_freq: 100000
          n_episodes: 50
      - corridor_nmpc.training.ComputeBudget:
          cpu_minutes: 30
  - - clip_range
    - 0.2
  - - ent_coef
    - 0.0
  - - env_wrapper
    - - corridor_env.wrappers.ContactCost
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
    - 1500000.0
  - - normalize
    - '{''norm_obs'': True, ''norm_reward'': True, ''clip_obs'': 10.0, ''clip_reward'':
      1.0e6}'
  - - policy
    - MlpPolicy
  - - policy_kwargs
    - dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))
  - - target_kl
    - 0.02
  - - vf_coef
    - 0.5
