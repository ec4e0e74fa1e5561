"""The registered Gymnasium ids of the project's envs, defined once (``corridor_env`` registers them)."""

#: The scenarios: ``gym.make(ENV_ID, scenario=...)`` (entry point ``corridor_env.env:make_checked_env``,
#: the env ``corridor_env.env.CorridorTrackingEnv``; vector entry point in ``corridor_env.vector_env``).
ENV_ID = "CorridorTracking-v0"
#: The RL training distribution (entry point ``corridor_env.training_distribution:RandomTrackingEnv``).
RANDOM_ENV_ID = "CorridorTrackingRandom-v0"
