"""Alembic environment: runs on the connection handed in by :func:`app.db.session.upgrade_schema`."""

from alembic import context

from app.db.models import Base

connection = context.config.attributes.get("connection")
if connection is None:  # `alembic` command line: use the configured URL
    from app.core.config import get_settings
    from app.db.session import make_engine

    connection = make_engine(get_settings().resolved_database_url).connect()

context.configure(connection=connection, target_metadata=Base.metadata, render_as_batch=True)
with context.begin_transaction():
    context.run_migrations()
