"""docker-compose.yml is valid against the compose-spec JSON schema (no Docker engine runs
here) and wires what the service needs."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
COMPOSE = ROOT / "docker-compose.yml"


def test_compose_file_matches_compose_spec():
    exe = shutil.which("check-jsonschema") or str(Path(sys.executable).parent / "check-jsonschema")
    if not Path(exe).exists():
        pytest.skip("check-jsonschema is not installed")
    r = subprocess.run([exe, "--builtin-schema", "vendor.compose-spec", str(COMPOSE)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


def test_compose_services_healthchecks_and_dependencies():
    import yaml

    spec = yaml.safe_load(COMPOSE.read_text())
    services = spec["services"]
    assert {"api", "worker-mesh", "worker-motion", "redis", "postgres"} <= set(services)
    for name, svc in services.items():
        assert "healthcheck" in svc, name
    for name in ("api", "worker-mesh", "worker-motion"):
        deps = services[name]["depends_on"]
        assert deps["redis"]["condition"] == "service_healthy"
        assert deps["postgres"]["condition"] == "service_healthy"
        assert "artifacts:/var/lib/armature" in services[name]["volumes"]
        env = services[name]["environment"]
        assert env["ARMATURE_BROKER_URL"].startswith("redis://redis")
        assert env["ARMATURE_DATABASE_URL"].startswith("postgresql://")
    assert "--queues" in services["worker-mesh"]["command"]
    assert services["worker-mesh"]["command"][services["worker-mesh"]["command"].index("--queues") + 1] == "mesh"
    assert "artifacts" in spec["volumes"]
    assert (ROOT / "Dockerfile").is_file()
