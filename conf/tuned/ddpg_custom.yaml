# @package _global_
# env=custom: no per-problem settings. A user problem runs conf/algo/ddpg.yaml's defaults, whose
# stages stop once their score has converged (algo.train.stop); override any key on the command
# line, or bound the whole run with budget.minutes=N
