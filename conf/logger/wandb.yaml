# Weights & Biases (pip install -e '.[tracking]'), offline by default: the run is written to
# <run>/wandb/offline-run-*; upload it later with `wandb sync <that folder>`, or log online
# with logger.wandb.offline=false (after `wandb login`).
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  project: tsrep
  name: ${model.name}_seed${seed}
  group: ${dataset.name}
  save_dir: ${paths.output_dir}
  offline: true
  log_model: false          # the run folder keeps the checkpoint
