# @package _global_
# env=custom: no per-problem defaults (a user problem brings its own budget as overrides, e.g.
# algo.stages.H.updates=...)
