"""schemathesis against the app's own /openapi.json (in-process ASGI): for generated
requests to every operation there is no 5xx and every response (problem+json errors
included) matches the documented schema."""

from __future__ import annotations

import os
import tempfile

os.environ.setdefault("ARMATURE_DATA_DIR", tempfile.mkdtemp(prefix="armature-test-env-"))

import schemathesis  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402
from schemathesis.checks import positive_data_acceptance  # noqa: E402

from app.main import create_app  # noqa: E402
from app.settings import Settings  # noqa: E402

_app = create_app(Settings(data_dir=tempfile.mkdtemp(prefix="armature-schemathesis-"),
                           max_upload_bytes=256 * 1024))
schema = schemathesis.openapi.from_asgi("/openapi.json", _app)


@schema.parametrize()
@settings(max_examples=12, deadline=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
def test_api_conforms_to_its_schema(case):
    # Uploads are also judged by their file type and bytes, which no JSON schema can say,
    # so a schema-valid upload may rightly get 415/422: skip only that one check.
    excluded = [positive_data_acceptance] if case.method == "POST" else []
    case.call_and_validate(excluded_checks=excluded)
