# @package _global_
# algo=tabular needs no per-problem tuning
