# ras_torchrl, composed by Hydra. Groups: env/ (problem), algo/ (ddpg | tabular), logger/, experiment/.
#   python -m ras_torchrl stage=all env=double_integrator       # H, V, RA, then the paper's evaluation
#   python -m ras_torchrl stage=H env=harvester
#   python -m ras_torchrl stage=V env=harvester h_checkpoint=<stage-H run dir or .pt file>
#   python -m ras_torchrl env=double_integrator algo=tabular    # exact grid solution and CLBF baseline
#   python -m ras_torchrl -m env=double_integrator seed=0,1,2   # a sweep, one run dir each
# Later entries win: this file beats env/, algo/ and logger/; tuned/ beats this file; experiment/
# beats everything (tests/test_config.py checks that every preset's values arrive).
defaults:
  - env: double_integrator
  - algo: ddpg
  # the grid solver's settings, used as ground truth for 2-D problems (eval.grid)
  - algo@eval.grid: tabular
  - logger: csv
  - _self_
  # per-problem CPU defaults of the algorithm (budgets, network sizes): tuned/<algo>_<env>.yaml
  - tuned: ${algo}_${env}
  - experiment: null

# which stages to run (algo=ddpg): H | V | RA | all (H, V, RA, eval) | eval
stage: all
seed: 0
device: cpu  # or cuda
# torch intra-op threads (null: torch's default, one per core); use 1 per process in parallel sweeps
threads: null
# continue an interrupted run: point hydra.run.dir at its run directory and set resume=true
resume: false
# where finished stages come from when this run does not train them (checkpoint file or run dir);
# null: this run directory
h_checkpoint: null
v_checkpoint: null
ra_checkpoint: null

eval:
  # Claims 2 and 3 (PROBLEMS.md): starts inside / outside the learned RAS set, horizon
  n_inside: 1000
  n_outside: 1000
  steps: 500
  # adversaries besides the learned stage-V disturbance (the paper's); figures get their name as
  # suffix: bang_bang (a random vertex of the box every step), worst_case (every step, the sampled
  # disturbance that minimises the learned value of the next state; see ras_torchrl/evaluate.py)
  adversaries: [bang_bang, worst_case]
  worst_case_samples: 4  # uniform draws per step, besides the box's vertices and the learned actions
  # set quality during training (picks the best checkpoint): rollouts when there is no grid
  train_states: 1000
  train_steps: 200
  # 2-D problems: compare with the tabular sets (IoU) on the grid of eval.grid (= algo/tabular.yaml)
  grid_reference: true

hydra:
  run:
    dir: outputs/${env.name}/${stage}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}  # the overrides of each job are in <subdir>/.hydra/overrides.yaml
  job:
    chdir: false
