# ras_torchrl, composed by Hydra. Groups: env/ (problem), algo/ (ddpg | tabular), logger/, experiment/.
#   python -m ras_torchrl stage=all env=double_integrator       # H, V, RA, then the paper's evaluation
#   python -m ras_torchrl stage=H env=harvester
#   python -m ras_torchrl stage=V env=harvester h_checkpoint=<stage-H run dir or .pt file>
#   python -m ras_torchrl env=double_integrator algo=tabular    # exact grid solution and CLBF baseline
#   python -m ras_torchrl -m env=double_integrator seed=0,1,2   # a sweep, one run dir each
# Later entries win: this file beats env/, algo/ and logger/; tuned/ beats this file; experiment/
# beats everything (tests/test_config.py checks that every preset's values arrive).
defaults:
  # the keys' types (ras_torchrl/config.py): a value of the wrong type, or a key that does not
  # exist, is refused by name before the run starts
  - run_schema
  - env: double_integrator
  - algo: ddpg
  # the grid solver's settings, used as ground truth for 2-D problems (eval.grid)
  - algo@eval.grid: tabular
  - logger: csv
  - _self_
  # per-problem CPU defaults of the algorithm (budgets, network sizes): tuned/<algo>_<env>.yaml
  - tuned: ${algo}_${env}
  - experiment: null

# which stages to run (algo=ddpg): H | V | RA | all (H, V, RA, eval, export) | eval | export | certify
stage: all
seed: 0
# set by the presets made for one problem (experiment=vtol_fast, paper_vtol, paper_harvester):
# a run that picks another env= with them is refused
preset_env: null
device: cpu  # or cuda
# torch intra-op threads (null: torch's default, one per core); use 1 per process in parallel sweeps
threads: null
# tqdm bars: auto (on a terminal only: off in SLURM, Docker and CI logs, and with TQDM_DISABLE=1),
# true or false. Every evaluation of a stage also logs a line: update, updates/s, score, time left
progress_bar: auto
# continue an interrupted run: point hydra.run.dir at its run directory and set resume=true
resume: false
# a plan (e.g. stage=all) within this many minutes of wall clock; null: no limit (each stage runs to
# algo.stages.<S>.updates or its stop rule). When a step starts it gets its share of the time left
# (share / the shares of it and the steps after it): a training stage stops there (stop_<S>: time),
# the evaluation starts no adversary after it and stops the falsifier there (ras_torchrl/budget.py).
# A resumed run gets a new budget; a stage that stopped at its share stays done
budget:
  minutes: null
  shares: {H: 0.25, V: 0.3, RA: 0.2, eval: 0.25}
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
  # adversaries besides the learned stage-V disturbance (the paper's), each against pi_RAS and the
  # RA policy (ras_torchrl/verification/arena.py); figures get their name as suffix, and "_strongest" all
  # of them at once (a start succeeds only if it does against every adversary):
  #   bang_bang      a random vertex of the box every step
  #   worst_case     every step, the sampled disturbance that minimises the learned value of the next state
  #   best_response  a fresh disturbance trained against the frozen control (stage-H then stage-V rule)
  #   gradient       per start, an open-loop sequence optimised through the dynamics (falsification)
  adversaries: [bang_bang, worst_case, best_response, gradient]
  worst_case_samples: 4  # uniform draws per step, besides the box's vertices and the learned actions
  best_response:
    # gradient updates per stage (H, then V) and per control policy; networks, optimiser, collector
    # and the per-stage tau, discount and episodes are the run's algo.* settings
    updates: 1000
    batch_size: 256  # null: algo.stages.<H|V>.batch_size (cost per update grows with it)
  gradient:
    # a search that runs until it stops finding failures (ras_torchrl/verification/falsifier.py)
    iterations: 60     # cap on the Adam steps of one attack (its cost: docs/benchmarks.md)
    patience: 20       # it stops once this many steps in a row falsified no new start
    restarts: 3        # the learned adversary's sequence, each box vertex held, then uniform and bang-bang
    lr: 0.5            # Adam step, in units of the box's half-width (bang-bang optima: large steps)
    # leading steps optimised (null: the whole rollout, eval.steps); later steps keep the restart's
    # sequence, and the whole horizon is re-rolled at the end
    horizon: null
    temperature: 0.05  # of the soft minima in the robustness (margin units)
    final_steps: 1     # the last states whose g enters the robustness (1: the protocol's RAS task)
    batch: 3072        # trajectories per forward/backward pass (bounds the memory)
  plot_counterexamples: 16  # strongest-adversary counterexamples re-rolled and plotted in report.md
  # set quality during training (picks the best checkpoint and ends a stage, algo.train.stop):
  # rollouts of the stage's policy from this many starts, over train_steps steps (null: eval.steps,
  # the horizon Claims 2 and 3 judge; a shorter one counts a reach slower than it as a failure)
  train_states: 1000
  train_steps: null
  # 2-D and 3-D problems: compare with the tabular sets (IoU) on the grid of eval.grid
  # (= algo/tabular.yaml; 3-D problems use eval.grid.three_d)
  grid_reference: true
  # policy or value (with the grid reference): from up to this many starts in the grid's RAS set
  # that {V > 0} misses, the success of pi_RAS and of pi_RAS looking one step ahead over the box
  # corners on the same V (ras_torchrl/verification/policy_gap.py); a clear gap warns that the actor
  # limits the set (algo.stages.V.network.corners). 0: off
  policy_gap: 500

# stage=export (the last step of stage=all): pi_RAS and the stage values in <run dir>/export/
export:
  formats: [onnx, torch_export]  # onnx: .onnx (ONNX Runtime and other engines); torch_export: .pt2
  check_states: 10000  # states (half inside T) where every file is compared with the Python policy
  # largest |difference| accepted; beyond it the export fails (figures in export.json). 1e-4 lies
  # between float32 rounding and what an export bug gives (measurements: docs/usage.md, "Export")
  tolerance: 1.0e-4

# stage=certify: a sound certificate for part of the learned RAS set, the grid cells of the sampling
# box from which pi_RAS does the RAS task against every disturbance sequence, as the environment
# steps (ras_torchrl/verification/certify.py; the proof: docs/certification.md). Writes
# <run dir>/certificate/ and the certificate_* figures of metrics.json
certify:
  # grid: cells of the sampling box (the proof: docs/certification.md); tubes: whole trajectories
  # from small start boxes inside the learned RAS set (ras_torchrl/verification/tubes.py); auto: the
  # grid up to max_dim state dimensions, tubes above
  method: auto
  tubes:
    starts: 100          # start boxes, centred on uniform states of the learned RAS set
    width: 0.002         # half-width of each start box, as a share of the sampling box's half-width
    steps: null          # the tubes' horizon (null: eval.steps)
    max_generators: 64   # the zonotopes' generators kept per step (more: tighter and slower)
  cells: 65536           # grid cells over the sampling box, as many along every state dimension
  # then, this many times, the grid is halved along every dimension where the certified set could
  # grow (the frontier), the other cells keeping their parents' bounds (at most 2^24 cells)
  splits: 2
  max_rounds: 10000      # cap on the reach rounds (each round adds the cells one step further out)
  action_margin: 1.0e-5  # actions widened by this share of their box's half-width (float32 networks)
  samples: 200000        # uniform states that measure the certified share of the learned set
  max_dim: 6             # method=grid refuses a problem with more state dimensions (cells^n)
  minutes: null          # stop bounding cells after this long: the cells left stay undecided
  after_all: false       # true: stage=all ends with certify (minutes on 2-D problems, more above)

hydra:
  run:
    dir: outputs/${env.name}/${stage}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    # <job number>_<the overrides the sweep varies>, e.g. 3_seed=1,algo.stages.V.tau=0.02
    # (ras_torchrl/sweep.py); every override of a job is in <subdir>/.hydra/overrides.yaml
    subdir: ${ras_sweep_subdir:${hydra.job.num},${hydra.sweep.dir},${hydra.overrides.task}}
  # at the end of a multirun, <sweep dir>/summary.md and summary.json: mean and standard error of
  # each figure of metrics.json over the seeds of each setting (ras_torchrl.sweep.SweepCallback)
  callbacks:
    sweep:
      _target_: ras_torchrl.sweep.SweepCallback
  job:
    chdir: false
    name: ras_torchrl  # the run directory's log: ras_torchrl.log
  help:
    app_name: ras_torchrl
    template: |
      ras_torchrl: robust Reach-Avoid-Stay control with deep RL (README.md has the full guide).

      Usage:  python -m ras_torchrl [key=value ...]        (or: ras-torchrl [key=value ...])
        stage=all env=harvester          H, V, RA, the evaluation (Claims 2, 3) and the export
        stage=H | V | RA | eval | export one step; V, eval and export read H (and V) from the run
                                         directory or from h_checkpoint= / v_checkpoint= / ra_checkpoint=
        experiment=quick env=vtol        a smoke run of every stage in about a minute
        algo=tabular env=double_integrator   the exact grid solution (2-D / 3-D problems)
        hydra.run.dir=<dir> resume=true  continue an interrupted run
        -m seed=0,1,2                    a sweep, one run directory each (hydra/launcher=joblib|local|slurm)

      Config groups (pick one with group=option; tuned/ follows algo and env by itself):
      $APP_CONFIG_GROUPS
      Print the composed configuration, with every key and default, without running anything:
        python -m ras_torchrl --cfg job [key=value ...]
      Hydra's own options (launchers, sweepers, run directory): python -m ras_torchrl --hydra-help
