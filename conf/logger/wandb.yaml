# Weights & Biases. Offline by default: runs are written to <run dir>/wandb and never need a
# network. To go online: `wandb login` once, then logger=wandb logger.mode=online
# (or export WANDB_MODE=online); `wandb sync <run dir>/wandb/offline-run-*` uploads offline runs.
name: wandb
mode: offline  # offline | online | disabled
project: ras_torchrl
