# SLURM through hydra-submitit-launcher: one job per run of a multirun (pip install ".[sweeps]")
#   python -m ras_torchrl -m hydra/launcher=slurm hydra.launcher.partition=<name> env=vtol seed=0,1,2
# Every key of submitit's SLURM queue is available under hydra.launcher (account, qos, gres, setup...).
defaults:
  - submitit_slurm
timeout_min: 240      # the VTOL's stage=all takes about 1 h on 2 cores
cpus_per_task: 2      # the CPU defaults are sized for 2 cores; set threads= to match if you change it
tasks_per_node: 1
mem_gb: 16
gpus_per_node: null   # 1, with device=cuda
array_parallelism: 64 # jobs of one sweep running at once
