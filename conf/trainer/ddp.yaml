# Lightning DDP. Every rank draws its own batches of dataset.batch_size (so the global batch
# is devices x batch_size), keeps the same NN bank (train representations gathered across
# ranks), and uses its own batch negatives. Clusterability and evaluation run on rank 0.
# CPU: `trainer=ddp trainer.accelerator=cpu trainer.devices=2` (gloo); GPUs: devices=<n>.
defaults:
  - default
  - _self_

strategy: ddp
devices: 2
use_distributed_sampler: false   # src.data.sampling_order.EpochBatches shards by rank itself
