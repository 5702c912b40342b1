# Local processes through hydra-submitit-launcher (same as slurm.yaml, no cluster): try a SLURM
# sweep on one machine first. Give each job one thread when they run side by side:
#   python -m ras_torchrl -m hydra/launcher=local threads=1 seed=0,1
defaults:
  - submitit_local
timeout_min: 240
cpus_per_task: 1
tasks_per_node: 1
gpus_per_node: 0
