"""Work off the request threads: the persistent job queue, the dispatcher and its solver processes,
and the interactive pool (designs, reports, validations)."""
