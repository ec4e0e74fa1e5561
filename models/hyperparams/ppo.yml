# rl-zoo3 hyperparameters for PPO on the corridor training distribution (docs/rl.md):
#   python -m corridor_nmpc.training --algo ppo --env CorridorTrackingRandom-v0 --gym-packages corridor_env \
#       --conf-file models/hyperparams/ppo.yml --seed K --eval-freq -1 --num-threads 1 --device cpu -f logs
# The zoo's continuous-control PPO conventions (VecNormalize on observations and rewards, 10 epochs,
# GAE 0.95, clip 0.2), gamma 0.99 (an effective horizon of 100 steps = 5 s), log_std_init -1
# (full-scale random torques throw the robot metres off the path within a second), target_kl 0.02
# and a linear learning-rate decay over n_timesteps (without them an earlier 1.5 M-step run
# collapsed at 0.6 M steps). clip_reward 1e6: VecNormalize's default of 10 clipped the reward tail
# of an episode ended off the path, so ending was no longer worse than staying. Budget: the
# ComputeBudget callback stops training after cpu_minutes of CPU time on one core (the same for
# every run of every algorithm); n_timesteps sets the schedule and must lie beyond what the budget
# reaches (1.5e6: at 30 CPU-minutes PPO reaches about 1.3 M steps; with 1e6 the 30-minute runs
# ended on the schedule after about 23 CPU-minutes, below the budget). ValidationCallback: 50 fixed
# draws of the training distribution (never the frozen test family), best_model.zip by return.
CorridorTrackingRandom-v0:
  n_envs: 2
  n_timesteps: !!float 1.5e6
  policy: 'MlpPolicy'
  env_wrapper:
    - corridor_env.wrappers.ContactCost
  normalize: "{'norm_obs': True, 'norm_reward': True, 'clip_obs': 10.0, 'clip_reward': 1.0e6}"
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
  callback:
    - corridor_nmpc.training.ValidationCallback:
        eval_freq: 100000
        n_episodes: 50
    - corridor_nmpc.training.ComputeBudget:
        cpu_minutes: 30
