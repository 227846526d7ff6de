_target_: lightning.pytorch.Trainer
accelerator: auto
devices: 1
max_steps: 2000
precision: 32-true             # bf16-mixed: bf16 autocast; 64-true: float64 as the reference
max_epochs: -1
log_every_n_steps: 10
enable_progress_bar: false     # src.callbacks.progress.StepProgress shows one bar over all steps
enable_model_summary: false
enable_checkpointing: false    # train.py writes checkpoints/last.ckpt itself
num_sanity_val_steps: 0
limit_val_batches: 0
