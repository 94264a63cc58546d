"""Artifact storage: the local-directory backend and the S3 backend against a real
S3-compatible server (moto's standalone server, started here)."""

from __future__ import annotations

import hashlib
import os
import tempfile
import uuid

import pytest

os.environ.setdefault("ARMATURE_DATA_DIR", tempfile.mkdtemp(prefix="armature-test-env-"))

from app.storage import LocalStorage, S3Storage, check_key  # noqa: E402
from tests.test_service_support import start_moto  # noqa: E402


@pytest.fixture(scope="module")
def moto_url():
    proc, url = start_moto()
    yield url
    proc.terminate()
    proc.wait(10)


@pytest.fixture(autouse=True)
def _fake_aws_credentials(monkeypatch):
    monkeypatch.setenv("AWS_ACCESS_KEY_ID", "testing")
    monkeypatch.setenv("AWS_SECRET_ACCESS_KEY", "testing")


@pytest.fixture(params=["local", "s3"])
def storage(request, tmp_path):
    if request.param == "local":
        return LocalStorage(tmp_path / "store")
    url = request.getfixturevalue("moto_url")
    return S3Storage(f"armature-test-{uuid.uuid4().hex[:8]}", prefix="p", endpoint_url=url,
                     create_bucket=True)


def test_put_get_delete_round_trip(storage, tmp_path):
    data = bytes(range(256)) * 5000  # 1.28 MB: several chunks / a multipart-sized body
    src = tmp_path / "src.bin"
    src.write_bytes(data)
    stored = storage.put_file("jobs/abc/skeleton.bvh", src)
    assert stored.sha256 == hashlib.sha256(data).hexdigest() and stored.size == len(data)
    assert storage.exists("jobs/abc/skeleton.bvh")
    with storage.open("jobs/abc/skeleton.bvh") as f:
        assert f.read() == data
    dest = tmp_path / "dest.bin"
    storage.fetch("jobs/abc/skeleton.bvh", dest)
    assert dest.read_bytes() == data
    b = storage.put_bytes("jobs/abc/report.json", b"{}")
    assert b.sha256 == hashlib.sha256(b"{}").hexdigest()
    storage.put_bytes("jobs/abcd/other.json", b"{}")  # a sibling with a common prefix
    assert storage.delete_prefix("jobs/abc") == 2
    assert not storage.exists("jobs/abc/skeleton.bvh")
    assert storage.exists("jobs/abcd/other.json")
    storage.delete("jobs/abcd/other.json")
    assert not storage.exists("jobs/abcd/other.json")
    storage.ping()


def test_keys_cannot_escape(storage):
    for bad in ("../x", "a/../../x", "/abs", "a//b", "a\\b", "", "a/./b"):
        with pytest.raises(ValueError):
            storage.put_bytes(bad, b"x")
    assert check_key("uploads/ab/abcdef") == "uploads/ab/abcdef"


def test_local_write_is_atomic(tmp_path, monkeypatch):
    st = LocalStorage(tmp_path / "store")
    st.put_bytes("a/b.bin", b"old")

    class Boom(Exception):
        pass

    class Exploding:
        def __init__(self):
            self.n = 0

        def read(self, n):
            self.n += 1
            if self.n > 1:
                raise Boom
            return b"partial"

        def __enter__(self):
            return self

        def __exit__(self, *a):
            return False

    import builtins

    real_open = builtins.open

    def fake_open(path, mode="r", *a, **kw):
        if str(path).endswith("src.bin"):
            return Exploding()
        return real_open(path, mode, *a, **kw)

    src = tmp_path / "src.bin"
    src.write_bytes(b"new content")
    monkeypatch.setattr(builtins, "open", fake_open)
    with pytest.raises(Boom):
        st.put_file("a/b.bin", src)
    monkeypatch.undo()
    assert (tmp_path / "store/a/b.bin").read_bytes() == b"old"
    assert [p.name for p in (tmp_path / "store/a").iterdir()] == ["b.bin"]  # no temp left


def test_service_on_s3_storage(moto_url, tmp_path):
    """The API stores uploads in the bucket and serves artifacts out of it."""
    from fastapi.testclient import TestClient

    from app.main import create_app
    from app.settings import Settings
    from tests.test_service_support import TINY_BVH
    from workers.tasks import execute

    s = Settings(data_dir=tmp_path / "var", storage="s3", s3_endpoint_url=moto_url,
                 s3_bucket=f"svc-{uuid.uuid4().hex[:8]}", s3_prefix="armature")
    with TestClient(create_app(s)) as c:
        job = c.post("/v1/motions", files={"recording": ("w.bvh", TINY_BVH.encode())}).json()
        assert execute(job["id"], s) == "succeeded"
        r = c.get(f"/v1/motions/{job['id']}/motion.bvh")
        assert r.status_code == 200 and r.content == TINY_BVH.encode()
        assert c.get("/readyz").json()["checks"]["storage"]["ok"]
    assert not (tmp_path / "var" / "artifacts").exists()
