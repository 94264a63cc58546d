"""Alembic environment: runs on the connection handed over by ``app.db.session.init_db``
(or on ``ARMATURE_DATABASE_URL`` / the default SQLite file from the command line)."""

from alembic import context

from app.db.models import Base

target_metadata = Base.metadata
config = context.config


def run() -> None:
    conn = config.attributes.get("connection")
    if conn is None:
        from app.db.session import get_engine
        from app.settings import Settings

        with get_engine(Settings().resolved_database_url).connect() as c:
            context.configure(connection=c, target_metadata=target_metadata,
                              render_as_batch=True)
            with context.begin_transaction():
                context.run_migrations()
            c.commit()
        return
    context.configure(connection=conn, target_metadata=target_metadata, render_as_batch=True)
    with context.begin_transaction():
        context.run_migrations()


run()
