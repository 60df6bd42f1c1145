"""The learning library stands alone: importing it pulls in no web, database or hardware code."""

from __future__ import annotations

import json
import subprocess
import sys


def test_import_pulls_no_web_database_or_hardware_code() -> None:
    code = (
        "import json, sys; import sonorepro.learning; "
        "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in "
        "('fastapi', 'sqlalchemy', 'starlette', 'uvicorn', 'redis', 'rq', 'viser', 'rtde_control', 'serial') "
        "or m.startswith('sonorepro.hardware') or m.startswith(('sonorepro.api', 'sonorepro.store')))))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert json.loads(result.stdout) == []
