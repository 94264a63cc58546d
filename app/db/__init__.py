"""Job records in SQL (SQLAlchemy 2): models, engine/session, migrations."""

from app.db.models import Base, Job, RetargetEntry
from app.db.session import get_engine, init_db, session_scope

__all__ = ["Base", "Job", "RetargetEntry", "get_engine", "init_db", "session_scope"]
