# VTOL taxi, 18-D (paper Sec. V-B-1). Constants: PROBLEMS.md section 3.
name: vtol
# any constant of envs.VTOL, e.g. {d_max: 0.2}
overrides: {}
