"""PPO / PPO-LSTM behaviour policies (`ldt train-policy`), one concern a module.

`config` (TrainPolicyConfig, presets, config.json), `envs` (the training env), `card` (learning curve, model
card); the trainer is `ldt/training/ppo.py`, the verb `ldt/cli/train_policy.py`. Nothing is re-exported here, so
importing `ldt.models.ppo.config` loads no trainer, evaluator or policy.
"""
