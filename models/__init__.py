"""Package data: the shipped RL models (one directory each) and their hyperparameter files."""
