run:
  dir: ${paths.root}/${dataset.name}/${model.name}/seed${seed}_${now:%Y-%m-%d_%H-%M-%S}
sweep:
  dir: ${paths.root}/multirun/${now:%Y-%m-%d_%H-%M-%S}
  # "./" keeps the folder inside sweep.dir when no override is left in the name
  # (`-m 'seed=range(5)'` alone: override_dirname is empty, and "/seed0" would be the root)
  subdir: ./${hydra.job.override_dirname}/seed${seed}
job:
  chdir: false
  config:
    override_dirname:
      # seed groups runs of one configuration; paths and thread counts would only clutter
      # (a "/" in a value would even nest folders)
      exclude_keys: [seed, threads, debug, dataset.root, dataset.path, dataset.test_path, sweep_source_check,
                     overwrite, results, results_root]
callbacks:
  # every multirun: counts finished (skipped) jobs and records src/ + conf/ for the jobs'
  # source check; the experiments add their `require` keys to it
  sweep:
    _target_: src.experiments.sweep.SweepCallback
  # single runs: refuses a fresh run into a folder that holds a run (resume=true /
  # overwrite=true), and keeps a resumed run's own .hydra/ files (src.run.guard)
  run_folder:
    _target_: src.run.guard.RunFolderGuard
