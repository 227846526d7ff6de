_target_: lightning.pytorch.Trainer
accelerator: auto
devices: 1
max_steps: 2000
# auto: 32-true (bf16 lowered JapaneseVowels' NMI by 1.1 fp32 std: docs/performance.md).
# auto-bf16: bf16-mixed where the device has native bf16 (AMX-BF16 CPU, Ampere+ GPU), else
# 32-true (src.machine.hardware.resolve_precision). bf16-mixed: bf16 autocast everywhere (4-11x
# slower on CPUs without AMX); 32-true; 64-true: float64 as the reference.
precision: auto
max_epochs: -1
log_every_n_steps: 10
enable_progress_bar: false     # src.callbacks.progress.StepProgress shows one bar over all steps
enable_model_summary: false
enable_checkpointing: false    # train.py writes checkpoints/last.ckpt itself
num_sanity_val_steps: 0
limit_val_batches: 0
