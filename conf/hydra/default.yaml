run:
  dir: ${paths.root}/${dataset.name}/${model.name}/${now:%Y-%m-%d_%H-%M-%S}_seed${seed}
sweep:
  dir: ${paths.root}/multirun/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.override_dirname}/seed${seed}
job:
  chdir: false
  config:
    override_dirname:
      # seed groups runs of one configuration; paths and thread counts would only clutter
      # (a "/" in a value would even nest folders)
      exclude_keys: [seed, threads, dataset.root, dataset.path, dataset.test_path]
