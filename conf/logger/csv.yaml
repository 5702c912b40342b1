# CSV scalars under <run dir>/logs/
name: csv
