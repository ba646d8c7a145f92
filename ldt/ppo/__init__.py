"""PPO / PPO-LSTM behaviour policies (`ldt train-policy`), one concern a module.

`config` (TrainPolicyConfig, presets, config.json), `envs` (the training env), `training` (model, callbacks,
`train`), `card` (learning curve, model card). The verb itself is `ldt/train_policy.py`.
"""

from ldt.thirdparty import quiet_gym

quiet_gym()  # before stable-baselines3 (imported below) imports old gym and it prints its banner

from ldt.ppo.card import plot_learning_curve, read_episodes, write_card
from ldt.ppo.config import (ALGOS, CKPT_DIR, CURVE_PNG, EPISODES_CSV, MODEL_FILE, PRESETS, VECNORM_FILE,
                            TrainPolicyConfig, read_config, write_config)
from ldt.ppo.envs import ActionRepeat, make_training_env
from ldt.ppo.training import activation, algo_class, build_model, evaluate, latest_checkpoint, train

__all__ = ["ALGOS", "CKPT_DIR", "CURVE_PNG", "EPISODES_CSV", "MODEL_FILE", "PRESETS", "VECNORM_FILE",
           "TrainPolicyConfig", "ActionRepeat", "activation", "algo_class", "build_model", "evaluate",
           "latest_checkpoint", "make_training_env", "plot_learning_curve", "read_config", "read_episodes",
           "train", "write_card", "write_config"]
