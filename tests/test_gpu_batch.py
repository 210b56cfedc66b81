"""benchmarks/gpu_batch.sh, the GPU studies' driver: it parses, names its parts, keeps a log per part in $OUT
and refuses an unknown part without running anything (the parts themselves need a CUDA device)."""

from __future__ import annotations

import subprocess
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "gpu_batch.sh"


def test_script_parses_and_documents_its_parts():
    subprocess.run(["bash", "-n", str(SCRIPT)], check=True)
    text = SCRIPT.read_text()
    for part in ("st3d", "speed", "drops", "frontier", "impact", "wetting3d", "base"):
        assert f"#   {part}" in text and f"    {part})" in text


def test_unknown_part_is_reported_in_its_log(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run(
        ["bash", str(SCRIPT), "no_such_part"],
        env={"PATH": "/usr/bin:/bin", "OUT": str(out), "TAG": "t"},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0
    log = out / "gpu_batch_t_no_such_part.log"
    assert "unknown part no_such_part" in log.read_text()
