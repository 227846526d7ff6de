root: outputs
# The run folder; set by Hydra (hydra.run.dir / hydra.sweep.dir) when run from the CLI.
output_dir: ${hydra:runtime.output_dir}
