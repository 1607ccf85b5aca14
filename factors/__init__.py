"""The estimator: GTSAM factor graph, robust solver, accuracy checks, condition terms, live campaigns, drift.

Imports point one way (``app -> factors -> kinematics``). Sub-packages by stage family
(docs/architecture.md): ``problem`` (what every stage evaluates), ``solve`` (the calibration
pipeline), ``result`` (the Result document, registration, validation), ``accuracy`` (the
accuracy block), ``terms`` (condition terms), ``live`` (live campaigns), ``drift``. Shared by
all: ``options`` (the options document) and ``thresholds`` (every threshold, named once).
"""
