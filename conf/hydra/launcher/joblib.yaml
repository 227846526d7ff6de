# Local parallel jobs (Hydra's joblib launcher): python -m src.train -m hydra/launcher=joblib ...
# Sized to the machine: n_jobs -1 runs one job per CPU core joblib sees (CPU affinity and
# cgroup limits included), and joblib's loky workers cap each job's OpenMP / BLAS / torch
# threads at cores // n_jobs, so jobs do not oversubscribe the cores. With big datasets or a
# GPU, fewer jobs: hydra.launcher.n_jobs=2. Timings (experiment=training_time) want the
# default sequential launcher instead.
# (This file shares its name with the plugin's schema, so Hydra validates every key below.)
_target_: hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher
n_jobs: -1                # concurrent jobs; -1 = one per core
backend: null             # null: loky processes (prefer below)
prefer: processes
require: null
verbose: 0                # > 0 prints joblib's progress messages
timeout: null             # per job, null = none
pre_dispatch: 2*n_jobs
batch_size: auto
temp_folder: null
max_nbytes: null
mmap_mode: r
