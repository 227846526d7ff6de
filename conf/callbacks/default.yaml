clusterability:
  _target_: src.callbacks.clusterability.Clusterability
  every_n_epochs: 50
  seed: ${seed}
bank_refresh:
  _target_: src.callbacks.bank.BankRefresh
  every_n_steps: ${oc.select:model.bank.refresh_every_n_steps,null}
progress:
  _target_: src.callbacks.progress.StepProgress
  refresh_every: 10
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
