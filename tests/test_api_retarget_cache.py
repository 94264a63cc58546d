"""The cached ``GET /v1/retarget`` path (hot index on the event loop): it must answer
exactly what the slow path would — strong ETag, 304, 404 for jobs deleted or owned by
another key, 409 for jobs that are no longer succeeded — even when the change was made by
another process straight in the database. Job rows and the cached result are written
directly, so no retargeting runs here."""

from __future__ import annotations

import hashlib
import os

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import delete, update

from app import jobs as J
from app.api.deps import key_digest
from app.api.routes.retarget import RETARGET_VERSION
from app.db.models import Job, RetargetEntry
from app.db.session import session_scope
from app.main import create_app
from app.settings import Settings

KEY1, KEY2 = "key-one-0123456789", "key-two-0123456789"


def _job(job_id: str, kind: str, art_sha: str, owner: str | None) -> Job:
    name = "skeleton.bvh" if kind == "skeleton" else "motion.bvh"
    return Job(id=job_id, kind=kind, status="succeeded", progress=1.0, created_at=J.utcnow(),
               attempts=1, input_filename="x.bvh", input_ext="bvh", input_size=1,
               input_sha256="0" * 64, input_key="uploads/x", params={}, owner=owner,
               artifacts={name: {"key": f"jobs/{job_id}/{name}", "sha256": art_sha,
                                 "media_type": "application/octet-stream", "size": 1}})


@pytest.fixture()
def cached(tmp_path):
    """An app with API keys, a succeeded skeleton + motion of KEY1 and their stored result."""
    settings = Settings(data_dir=tmp_path / "var", api_keys=[KEY1, KEY2])
    app = create_app(settings)
    body = b"HIERARCHY\n" + os.urandom(300_000)
    stored = app.state.storage.put_bytes("retarget/ab/result.bvh", body)
    owner = key_digest(KEY1)[:32]
    key = hashlib.sha256(f"{RETARGET_VERSION}\n{'1' * 64}\n{'2' * 64}\n0\nnone".encode()).hexdigest()
    with session_scope(settings.resolved_database_url) as s:
        s.add(_job("skel-1", "skeleton", "1" * 64, owner))
        s.add(_job("mot-1", "motion", "2" * 64, owner))
        s.add(RetargetEntry(key=key, skeleton_job="skel-1", motion_job="mot-1",
                            storage_key=stored.key, sha256=stored.sha256, size=stored.size))
    with TestClient(app) as client:
        yield client, settings, body


Q = "/v1/retarget?skeleton=skel-1&motion=mot-1"


def test_cached_answer_has_a_strong_etag_and_304(cached):
    client, _, body = cached
    k1 = {"X-API-Key": KEY1}
    for _ in range(3):  # cold (threadpool), then hot (event loop, body from memory)
        r = client.get(Q, headers=k1)
        assert r.status_code == 200 and r.content == body
        assert r.headers["etag"] == f'"{hashlib.sha256(body).hexdigest()}"'
        assert r.headers["content-disposition"].startswith("attachment;")
        assert r.headers["content-type"] == "application/octet-stream"
    etag = r.headers["etag"]
    r304 = client.get(Q, headers={**k1, "If-None-Match": f'"x", {etag}'})
    assert r304.status_code == 304 and r304.headers["etag"] == etag and not r304.content
    assert client.get(Q, headers={**k1, "If-None-Match": '"other"'}).content == body
    head = client.head(Q, headers=k1)
    assert head.status_code == 200 and head.headers["etag"] == etag and not head.content


def test_hot_entry_is_scoped_to_its_key(cached):
    client, _, body = cached
    assert client.get(Q, headers={"X-API-Key": KEY1}).content == body  # warm
    r = client.get(Q, headers={"X-API-Key": KEY2})
    assert r.status_code == 404 and r.headers["content-type"].startswith("application/problem+json")
    assert client.get(Q).status_code == 401


@pytest.mark.parametrize("change, status", [
    (lambda s: s.execute(update(Job).where(Job.id == "mot-1").values(status="running")), 409),
    (lambda s: s.execute(delete(Job).where(Job.id == "skel-1")), 404),
    (lambda s: s.execute(update(Job).where(Job.id == "mot-1").values(kind="skeleton")), 404),
])
def test_hot_entry_follows_the_job_rows(cached, change, status):
    client, settings, body = cached
    k1 = {"X-API-Key": KEY1}
    assert client.get(Q, headers=k1).content == body  # warm
    with session_scope(settings.resolved_database_url) as s:  # e.g. another API process
        change(s)
    r = client.get(Q, headers=k1)
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    assert r.json()["status"] == status
