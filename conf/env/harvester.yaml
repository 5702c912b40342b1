# Tractor unloading a moving harvester (paper Sec. V-B-2). Constants: PROBLEMS.md section 2.
name: harvester
# any constant of envs.Harvester, e.g. {harvester_speed: 1.2}
overrides: {}
