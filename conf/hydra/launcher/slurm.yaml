# SLURM through submitit (Hydra's submitit launcher): one SLURM job (array task) per sweep job,
# the experiments unchanged:
#   python -m src.train -m experiment=ablation dataset=wmr hydra/launcher=slurm \
#       hydra.launcher.partition=gpu hydra.launcher.account=<project> hydra.launcher.timeout_min=120
# The launcher waits for the array to finish (keep it in tmux/screen, or on a login node with
# nohup); submitit's logs are in <sweep dir>/.submitit/<job id>/. A job that did not finish
# is simply run again by rerunning the same command with hydra.sweep.dir=<that folder>
# (finished runs are skipped). Every sbatch option not listed: hydra.launcher.additional_parameters.
defaults:
  - submitit_slurm
  - _self_

timeout_min: 180          # wall-time limit of each job (sbatch --time); 2000 steps are minutes
cpus_per_task: 4          # sbatch --cpus-per-task; also torch's thread count (threads=null)
gpus_per_node: 1          # sbatch --gpus-per-node; 0 for CPU-only partitions
tasks_per_node: 1         # one process per job (DDP: see trainer=ddp)
mem_gb: 16                # sbatch --mem, per node
nodes: 1
partition: null           # sbatch --partition, e.g. gpu
account: null             # sbatch --account
qos: null                 # sbatch --qos
constraint: null          # sbatch --constraint, e.g. a100
exclude: null             # sbatch --exclude, nodes to avoid
array_parallelism: 64     # most array tasks running at once (sbatch --array=...%64)
max_num_timeout: 0        # requeues after a timeout; runs resume by rerunning the sweep instead
setup: null               # shell lines before the job, e.g. ["source .venv/bin/activate"]
additional_parameters: {} # any other sbatch option, e.g. {mail-type: END, mail-user: me@x.org}
