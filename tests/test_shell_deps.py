"""The shells depend one way (workers -> app, never app -> workers), and the job routes'
operation ids stay what clients generated code against (issue 15)."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

JOB_OPERATIONS = [
    ("POST", "/v1/skeletons", "create_skeleton_v1_skeletons_post"),
    ("GET", "/v1/skeletons/{job_id}", "get_skeleton_v1_skeletons__job_id__get"),
    ("DELETE", "/v1/skeletons/{job_id}", "delete_skeleton_v1_skeletons__job_id__delete"),
    ("GET", "/v1/skeletons/{job_id}/skeleton.bvh",
     "get_skeleton_skeleton_v1_skeletons__job_id__skeleton_bvh_get"),
    ("GET", "/v1/skeletons/{job_id}/curve_skeleton.json",
     "get_skeleton_curve_skeleton_v1_skeletons__job_id__curve_skeleton_json_get"),
    ("GET", "/v1/skeletons/{job_id}/report.json",
     "get_skeleton_report_v1_skeletons__job_id__report_json_get"),
    ("GET", "/v1/skeletons/{job_id}/contracted.ply",
     "get_skeleton_contracted_v1_skeletons__job_id__contracted_ply_get"),
    ("POST", "/v1/motions", "create_motion_v1_motions_post"),
    ("GET", "/v1/motions/{job_id}", "get_motion_v1_motions__job_id__get"),
    ("DELETE", "/v1/motions/{job_id}", "delete_motion_v1_motions__job_id__delete"),
    ("GET", "/v1/motions/{job_id}/motion.bvh",
     "get_motion_motion_v1_motions__job_id__motion_bvh_get"),
    ("GET", "/v1/motions/{job_id}/report.json",
     "get_motion_report_v1_motions__job_id__report_json_get"),
    ("GET", "/v1/skeletons/{job_id}/mesh.glb",
     "get_skeleton_mesh_v1_skeletons__job_id__mesh_glb_get"),
]


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def test_app_never_imports_workers():
    bad = [f"{p.relative_to(ROOT)}: {m}" for p in sorted((ROOT / "app").rglob("*.py"))
           for m in _imports(p) if m == "workers" or m.startswith("workers.")]
    assert not bad, bad


def test_api_process_loads_no_worker_module(tmp_path):
    code = ("import sys; from pathlib import Path; from app.settings import Settings; "
            "from app.main import create_app; "
            f"app = create_app(Settings(data_dir=Path({str(tmp_path)!r}))); app.openapi(); "
            "print(sorted(m for m in sys.modules if m == 'workers' or m.startswith('workers.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"


def test_job_routes_keep_their_operation_ids(tmp_path):
    from app.main import create_app
    from app.settings import Settings

    schema = create_app(Settings(data_dir=tmp_path / "var")).openapi()
    got = [(m.upper(), p, op["operationId"]) for p, ops in schema["paths"].items()
           for m, op in ops.items() if p.startswith(("/v1/skeletons", "/v1/motions"))
           and not p.endswith("rigged.glb")]
    assert got == JOB_OPERATIONS
    # the artifact downloads keep their documented bodies
    bvh = schema["paths"]["/v1/motions/{job_id}/motion.bvh"]["get"]["responses"]["200"]
    assert json.dumps(bvh["content"]) == json.dumps(
        {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}})


def test_worker_sends_and_api_produces_the_same_configuration(tmp_path):
    from app.queue import make_celery as producer
    from app.settings import Settings
    from workers.celery_app import make_celery

    s = Settings(data_dir=tmp_path / "var")
    a, w = producer(s), make_celery(s)
    for key in ("task_routes", "task_acks_late", "broker_transport_options",
                "task_default_queue", "task_serializer"):
        assert a.conf[key] == w.conf[key], key
    assert [q.name for q in a.conf.task_queues] == [q.name for q in w.conf.task_queues]
