# rl-zoo3 hyperparameters for PPO-Lagrangian (controllers/ppo_lagrangian.py, OmniSafe's PPOLag form),
# through the wrapper that registers the algorithm with the zoo (docs/rl.md):
#   python -m corridor_nmpc.training --algo ppo_lagrangian --env CorridorTrackingRandom-v0 \
#       --gym-packages corridor_env --conf-file models/hyperparams/ppo_lagrangian.yml --seed K \
#       --eval-freq -1 --num-threads 1 --device cpu -f logs
# PPO's entry (models/hyperparams/ppo.yml) unchanged except: the constrained cost is wall or body
# contact (corridor_env.wrappers.ContactCost, info["contact_cost"]); budget d = 51 samples per
# 631-sample episode, the mean validation contact cost of nmpc_improved rounded up (50.5 over the
# 50 full-length validation draws; kanayama_tl 197.7; `python scripts/validation_contact_cost.py`):
# OmniSafe's default of 25 is met by neither (a training circle of radius 1.04 m puts the body's
# outer corners through the wall for the whole episode under nmpc_improved), and an unreachable
# budget only drives the multiplier up at a constant rate. The budget constrains the training
# episodes' cost, where an episode ended 0.25 m off the path is also charged its remaining
# samples (up to 630 in one step); the cost advantage is therefore standardised where its spread
# exceeds one sample (cost_advantage), since a centred-only A_c of that size swamps the
# standardised reward advantage. Both changes follow the first run of this recipe with d = 25
# and a centred A_c (kept as a trial, docs/rl/trials/), whose multiplier rose linearly to 16.5
# while its validation contact cost stayed near 600. The multiplier starts at 0.001 and takes
# Adam steps of 0.035 per rollout (OmniSafe's defaults), the policy's learning rate decays
# linearly but not below 10 % (lr_floor).
# Checkpoints: feasibility first (validation contact cost within the budget), then return.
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
  cost_limit: 51.0
  lagrange_init: 0.001
  lagrange_lr: 0.035
  lagrange_max: 100.0
  cost_key: contact_cost
  lr_floor: 0.1
  cost_advantage: standardise
  callback:
    - corridor_nmpc.training.ValidationCallback:
        eval_freq: 100000
        n_episodes: 50
    - corridor_nmpc.training.ComputeBudget:
        cpu_minutes: 30
