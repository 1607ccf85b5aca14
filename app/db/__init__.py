"""Persistence (SQLAlchemy 2): the storage models, the engine and its migrations (alembic, in
``migrations/``), and every query (``crud``)."""
