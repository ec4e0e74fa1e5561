# rl-zoo3 hyperparameters for SAC on the corridor training distribution (docs/rl.md):
#   python -m corridor_nmpc.training --algo sac --env CorridorTrackingRandom-v0 --gym-packages corridor_env \
#       --conf-file models/hyperparams/sac.yml --seed K --eval-freq -1 --num-threads 1 --device cpu -f logs
# SB3/zoo continuous-control defaults (lr 3e-4, batch 256, tau 0.005, gamma 0.99, automatic
# entropy with the target -dim(A) = -2, [256, 256]); observations normalised, rewards not (the
# zoo's convention for SAC). Update-to-data ratio 1/4 (train_freq 4, gradient_steps 1 with one
# env): under a CPU budget the gradient steps are the cost, and at the default ratio of 1 the
# budget buys about a quarter of the samples. Chosen before any run, no trial runs (PPO got none
# either this round). The same ComputeBudget as PPO stops it.
CorridorTrackingRandom-v0:
  n_envs: 1
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  env_wrapper:
    - corridor_env.wrappers.ContactCost
  normalize: "{'norm_obs': True, 'norm_reward': False, 'clip_obs': 10.0}"
  learning_rate: !!float 3e-4
  buffer_size: 300000
  learning_starts: 5000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 4
  gradient_steps: 1
  ent_coef: 'auto'
  policy_kwargs: "dict(net_arch=[256, 256])"
  callback:
    - corridor_nmpc.training.ValidationCallback:
        eval_freq: 25000
        n_episodes: 50
    - corridor_nmpc.training.ComputeBudget:
        cpu_minutes: 30
