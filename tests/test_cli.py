"""The command-line entry in a fresh process: it renders, prints a progress line, and the
process exits cleanly (a GPU object left alive at interpreter exit would crash it)."""
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_cli(*args):
    return subprocess.run([sys.executable, os.path.join(ROOT, "tools", "cli.py"), *args],
                          capture_output=True, text=True, timeout=300)


def test_cli_render_and_export(tmp_path):
    out = tmp_path / "demo.png"
    proc = run_cli("render", "--demo", "--resolution", "64", "--out", str(out))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert out.stat().st_size > 0
    assert "rendered" in proc.stderr and "RedBox:" in proc.stdout
    proc = run_cli("export", "--demo", "--resolution", "64", "--out", str(tmp_path / "mi"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "mi" / "scene.xml").exists()
    lit = run_cli("render", "--demo", "--lit", "--resolution", "64", "--out", str(tmp_path / "lit.png"))
    assert lit.returncode == 0 and (tmp_path / "lit.png").stat().st_size > 0, lit.stderr[-2000:]
    bad = run_cli("render", "--demo", "--resolution", "64", "--out", str(tmp_path / "x.tiff"))
    assert bad.returncode == 1 and "unsupported output type" in bad.stderr


def test_cli_bad_blend_is_one_line(tmp_path):
    proc = run_cli("render", "--blend", str(tmp_path / "missing.blend"), "--out", str(tmp_path / "x.png"))
    assert proc.returncode == 1
    assert "no such .blend file" in proc.stderr and "Traceback" not in proc.stderr
    corrupt = tmp_path / "corrupt.blend"
    corrupt.write_bytes(b"not a blend file")
    proc = run_cli("export", "--blend", str(corrupt), "--out", str(tmp_path / "mi"))
    assert proc.returncode == 1 and "cannot open" in proc.stderr and "Traceback" not in proc.stderr
