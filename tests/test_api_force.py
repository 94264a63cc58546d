"""``?force=true`` always makes a new job, also when identical forced uploads arrive at
once (on PostgreSQL they used to queue on one row's lock and a third of them got a twin's
job back); one of them then answers later identical submissions."""

from __future__ import annotations

import os
import tempfile
from concurrent.futures import ThreadPoolExecutor

import pytest

os.environ.setdefault("ARMATURE_DATA_DIR", tempfile.mkdtemp(prefix="armature-test-env-"))

from fastapi.testclient import TestClient  # noqa: E402
from sqlalchemy import select  # noqa: E402

from app.db.models import Job  # noqa: E402
from app.db.session import get_sessionmaker  # noqa: E402
from app.main import create_app  # noqa: E402
from app.settings import Settings  # noqa: E402
from tests.test_service_support import TINY_BVH, PgSchema, postgres_available  # noqa: E402

N = 24


@pytest.fixture(params=["sqlite", "postgresql"])
def settings(request, tmp_path):
    if request.param == "sqlite":
        yield Settings(data_dir=tmp_path / "var")
        return
    if not postgres_available():
        pytest.skip("PostgreSQL is not reachable")
    pg = PgSchema()
    try:
        yield Settings(data_dir=tmp_path / "var", database_url=pg.url)
    finally:
        from app.db.session import reset_engines

        reset_engines()
        pg.drop()


def _post(client, force: bool):
    return client.post("/v1/motions" + ("?force=true" if force else ""),
                       files={"recording": ("walk.bvh", TINY_BVH.encode())})


def test_concurrent_forced_uploads_are_all_new_jobs(settings):
    with TestClient(create_app(settings)) as client:
        first = _post(client, False).json()
        with ThreadPoolExecutor(N) as ex:
            got = list(ex.map(lambda _: _post(client, True), range(N)))
        assert [r.status_code for r in got] == [202] * N
        ids = {r.json()["id"] for r in got}
        assert len(ids) == N and first["id"] not in ids
        with get_sessionmaker(settings.resolved_database_url)() as s:
            keyed = s.scalars(select(Job.id).where(Job.dedupe_key.is_not(None))).all()
        assert len(keyed) == 1 and keyed[0] in ids  # the slot moved to one forced job
        again = _post(client, False)
        assert again.status_code == 200 and again.json()["id"] == keyed[0]
