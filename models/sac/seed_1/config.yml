!!python/object/apply:collections.OrderedDict
- - - batch_size
    - 256
  - - buffer_size
    - 300000
  - - callback
    - - corridor_nmpc.training.ValidationCallback:
          eval_freq: 25000
          n_episodes: 50
      - corridor_nmpc.training.ComputeBudget:
          cpu_minutes: 30
  - - ent_coef
    - auto
  - - env_wrapper
    - - corridor_env.wrappers.ContactCost
  - - gamma
    - 0.99
  - - gradient_steps
    - 1
  - - learning_rate
    - 0.0003
  - - learning_starts
    - 5000
  - - n_envs
    - 1
  - - n_timesteps
    - 1000000.0
  - - normalize
    - '{''norm_obs'': True, ''norm_reward'': False, ''clip_obs'': 10.0}'
  - - policy
    - MlpPolicy
  - - policy_kwargs
    - dict(net_arch=[256, 256])
  - - tau
    - 0.005
  - - train_freq
    - 4
