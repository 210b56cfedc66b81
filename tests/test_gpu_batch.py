"""benchmarks/gpu_batch.sh, the GPU studies' driver: it parses, names its parts, keeps a log per part in $OUT
and refuses an unknown part without running anything (the parts themselves need a CUDA device)."""

from __future__ import annotations

import subprocess
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "gpu_batch.sh"


def test_script_parses_and_documents_its_parts():
    subprocess.run(["bash", "-n", str(SCRIPT)], check=True)
    text = SCRIPT.read_text()
    for part in (
        "st3d",
        "speed",
        "drops",
        "frontier",
        "frontier-tol",
        "frontier-fine",
        "impact",
        "wetting3d",
        "base",
        "profile",
        "cudatests",
        "prev",
        "dt-trace",
        "cg-fused",
        "ppe-operator",
        "impact-variants",
        "row-form-diff",
        "same-results",
    ):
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


def test_pack_leaves_one_archive_with_every_log(tmp_path):
    import tarfile

    out = tmp_path / "out"
    env = {"PATH": "/usr/bin:/bin", "OUT": str(out), "TAG": "t", "PACK": "1"}
    subprocess.run(["bash", str(SCRIPT), "no_such_part", "nor_this"], env=env, capture_output=True, timeout=60)
    assert sorted(p.name for p in out.iterdir()) == ["gpu_t.tgz"]  # a device call returns only a few files
    with tarfile.open(out / "gpu_t.tgz") as tar:
        names = {Path(n).name for n in tar.getnames()}
    assert {"gpu_batch_t_no_such_part.log", "gpu_batch_t_nor_this.log"} <= names


def test_two_packed_runs_in_one_out_keep_both_archives(tmp_path):
    # session 28: the second run's packing deleted the first run's archive and every other file in $OUT
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("kept")
    for tag in ("a", "b"):
        env = {"PATH": "/usr/bin:/bin", "OUT": str(out), "TAG": tag, "PACK": "1"}
        subprocess.run(["bash", str(SCRIPT), "no_such_part"], env=env, capture_output=True, timeout=60)
    assert sorted(p.name for p in out.iterdir()) == ["gpu_a.tgz", "gpu_b.tgz", "notes.txt"]
