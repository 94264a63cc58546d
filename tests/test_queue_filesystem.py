"""The embedded broker (kombu's filesystem transport as app.queue fixes it): a message is
never seen half-written (issue 26: under load a worker read an empty message file and
stopped with "Unrecoverable error: JSONDecodeError")."""

from __future__ import annotations

import os
import threading

import pytest
from kombu.transport import filesystem as kombu_fs

from app.queue import AtomicFilesystemTransport, make_celery
from app.settings import Settings


@pytest.fixture
def channel(tmp_path):
    app = make_celery(Settings(data_dir=tmp_path))
    with app.connection_for_write() as conn:
        ch = conn.default_channel
        assert isinstance(conn.transport, AtomicFilesystemTransport)
        yield ch


def test_a_message_being_written_is_invisible_to_the_consumer(channel, monkeypatch):
    started, release = threading.Event(), threading.Event()
    real_fdopen = os.fdopen

    class SlowFile:  # the producer stalls after creating its file, before writing it
        def __init__(self, f):
            self.f = f

        def write(self, data):
            started.set()
            release.wait(10)
            return self.f.write(data)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

    monkeypatch.setattr(os, "fdopen", lambda *a, **k: SlowFile(real_fdopen(*a, **k)))
    t = threading.Thread(target=channel._put, args=("motion", {"body": "x" * 1000}))
    t.start()
    try:
        assert started.wait(10)
        with pytest.raises(kombu_fs.Empty):  # kombu's own _put: an empty file, then a crash
            channel._get("motion")
    finally:
        release.set()
        t.join(10)
    monkeypatch.undo()
    assert channel._get("motion") == {"body": "x" * 1000}
    with pytest.raises(kombu_fs.Empty):
        channel._get("motion")
    assert not [n for n in os.listdir(channel.data_folder_in) if not n.endswith(".msg")]


def test_concurrent_producers_and_a_consumer_lose_and_break_nothing(channel):
    n_threads, each = 4, 150
    got: list[dict] = []
    done = threading.Event()

    def consume():
        while not done.is_set() or len(got) < n_threads * each:
            try:
                got.append(channel._get("motion"))
            except kombu_fs.Empty:
                if done.is_set() and len(got) >= n_threads * each:
                    return
    c = threading.Thread(target=consume)
    c.start()
    producers = [threading.Thread(target=lambda i=i: [channel._put("motion", {"i": i, "k": k})
                                                      for k in range(each)])
                 for i in range(n_threads)]
    for p in producers:
        p.start()
    for p in producers:
        p.join(60)
    done.set()
    c.join(60)
    assert sorted((m["i"], m["k"]) for m in got) == [(i, k) for i in range(n_threads)
                                                     for k in range(each)]
    assert channel._size("motion") == 0
