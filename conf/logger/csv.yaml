# CSV: <run>/csv/metrics.csv (one row per logged step) and <run>/csv/hparams.yaml.
csv:
  _target_: lightning.pytorch.loggers.CSVLogger
  save_dir: ${paths.output_dir}
  name: csv
  version: ""
