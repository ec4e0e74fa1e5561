# rl-zoo3 hyperparameters for PPO on the corridor training distribution:
#   python -m rl_zoo3.train --algo ppo --env CorridorTrackingRandom-v0 --gym-packages corridor_env \
#       --conf-file models/hyperparams/ppo.yml --seed 0 --eval-freq -1 --num-threads 1 --device cpu
# The zoo's continuous-control PPO conventions (its Pendulum/BipedalWalker entries: VecNormalize on
# observations and rewards, 10 epochs, GAE 0.95, clip 0.2), gamma 0.99 (effective horizon 100 steps
# = 5 s at dt = 0.05 s), log_std_init -1 (the zoo's MuJoCo entries use -2) because full-scale random
# torques throw the robot metres off the path within a second. target_kl 0.02 and a linear
# learning-rate decay (zoo syntax lin_3e-4, to 0 at n_timesteps): without them the action std shrinks
# to ~0.02 by 0.6 M steps, the KL per update grows to 0.1-0.5 and the policy collapses (validation
# latP95 0.019 m at 0.45 M steps, 2.2 m at 0.7 M). n_timesteps 1.5e6 is about what 50 min give;
# the WallClockLimit callback stops training after max_minutes anyway (the machine is shared). The zoo's own
# EvalCallback is switched off (--eval-freq -1): ValidationCallback validates on fixed random draws
# of the training distribution (never the test scenarios) and saves best_model.zip.
CorridorTrackingRandom-v0:
  n_envs: 2
  n_timesteps: !!float 1.0e6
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
  callback:
    - corridor_nmpc.training.ValidationCallback:
        eval_freq: 25000
        n_episodes: 10
    - corridor_nmpc.training.WallClockLimit:
        max_minutes: 30
