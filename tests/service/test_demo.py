"""``python -m service.demo FILE``: the README's main job, the embedded service end to end."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

from service.processes import service_env


def test_demo_prints_the_result_of_the_embedded_service(
    tmp_path: Path, paper_body: dict[str, Any]
) -> None:
    request = tmp_path / "request.json"
    request.write_text(json.dumps(dict(paper_body, starts=8)))
    done = subprocess.run(
        [sys.executable, "-m", "service.demo", str(request), "--workers", "2"],
        env=service_env(None),
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["chain"] == "planar_rr" and result["starts"]["total"] == 8
    assert "traces" not in result
    assert "8/8 starts" in done.stderr and "finished" in done.stderr
    assert f"best objective {result['best']['objective']:.4e}" in done.stderr
