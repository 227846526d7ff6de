# TensorBoard (the default): <run>/tb. Each file of conf/logger/ holds one named logger, so
# several compose into one dict: logger=[tensorboard,csv,mlflow] (src/run/loggers.py).
tensorboard:
  _target_: lightning.pytorch.loggers.TensorBoardLogger
  save_dir: ${paths.output_dir}
  name: tb
  version: ""
  default_hp_metric: false
