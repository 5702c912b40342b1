"""User-defined RAS problems, outside the package: ``env=custom env.problem=examples.<module>:<Class>``."""
