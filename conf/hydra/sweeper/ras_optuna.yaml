# Hyperparameter search with hydra-optuna-sweeper (TPE, pip install ".[sweeps]"): maximises what a
# run returns, the best set-quality score of the stage it trains (ras_torchrl.pipeline.objective;
# stage=all: stage V's). Trials run one after another on the configured launcher.
#   python -m ras_torchrl -m hydra/sweeper=ras_optuna stage=H env=harvester hydra.sweeper.n_trials=20
# Search other keys from the command line, e.g. 'algo.stages.H.tau=interval(0.002,0.05)'.
defaults:
  - optuna
direction: maximize
study_name: ras_torchrl
n_trials: 20
n_jobs: 1
sampler:
  seed: 0
params:
  algo.optim.critic_lr: tag(log, interval(1e-4, 3e-3))
  algo.optim.actor_lr: tag(log, interval(3e-5, 1e-3))
  algo.collector.sigma: interval(0.05, 0.3)
