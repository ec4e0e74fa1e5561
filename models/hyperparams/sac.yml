# rl-zoo3 hyperparameters for SAC on the corridor training distribution:
#   python -m rl_zoo3.train --algo sac --env CorridorTrackingRandom-v0 --gym-packages corridor_env \
#       --conf-file models/hyperparams/sac.yml --seed 0 --eval-freq -1 --num-threads 1 --device cpu
# SB3/zoo defaults for continuous control (lr 3e-4, batch 256, tau 0.005, gamma 0.99, automatic
# entropy, [256, 256]) with the zoo's learning_starts 10000; observations normalised, rewards not
# (the zoo's convention for SAC). n_timesteps is an upper bound: WallClockLimit stops training.
CorridorTrackingRandom-v0:
  n_envs: 2
  n_timesteps: !!float 2e6
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': False, 'clip_obs': 10.0}"
  learning_rate: !!float 3e-4
  buffer_size: 300000
  learning_starts: 10000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto'
  policy_kwargs: "dict(net_arch=[256, 256])"
  callback:
    - corridor_nmpc.training.ValidationCallback:
        eval_freq: 25000
        n_episodes: 10
    - corridor_nmpc.training.WallClockLimit:
        max_minutes: 50
