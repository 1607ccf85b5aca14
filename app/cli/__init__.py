"""The ``subcal`` command (console script ``app.cli.main:main``): the parser, one module per command
group, reading and writing files, and what it prints for a person. Kept light: ``subcal --help``
imports nothing of the estimator or the service."""
