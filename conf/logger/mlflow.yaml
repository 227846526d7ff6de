# MLflow (pip install -e '.[tracking]'): one MLflow run per training run, in the experiment
# named after the dataset. The default store is a local database, mlruns/mlflow.db, with the
# artefacts in mlruns/artifacts/ (relative to the working directory; browse with
# `mlflow ui --backend-store-uri sqlite:///mlruns/mlflow.db`, which needs the full `mlflow`
# package). Any store: logger.mlflow.tracking_uri=http://host:5000, or file:<folder> for
# MLflow's old file store (in maintenance mode since MLflow 3).
mlflow:
  _target_: lightning.pytorch.loggers.MLFlowLogger
  experiment_name: ${dataset.name}
  run_name: ${model.name}_seed${seed}
  tracking_uri: sqlite:///mlruns/mlflow.db
  artifact_location: null   # null: <folder of the sqlite database>/artifacts
  tags:
    run_dir: ${paths.output_dir}
  log_model: false          # the run folder keeps the checkpoint
