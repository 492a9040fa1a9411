"""Validate and build the extension zip with Blender's own extension CLI (from the bpy wheel):
`python tools/package.py --out dist` writes dist/glossy_planes-<version>.zip."""
import argparse
import glob
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def blender_ext_cli() -> str:
    import importlib.util
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise SystemExit("bpy is not installed in this Python: run `make venv` first")
    base = list(spec.submodule_search_locations)[0]
    hits = glob.glob(os.path.join(base, "*", "scripts", "addons_core", "bl_pkg", "cli", "blender_ext.py"))
    if not hits:
        raise SystemExit(f"Blender's extension CLI not found under {base}")
    return hits[0]


def version() -> str:
    with open(os.path.join(ROOT, "blender_manifest.toml"), encoding="utf-8") as f:
        for line in f:
            if line.startswith("version"):
                return line.split("=", 1)[1].strip().strip('"')
    raise SystemExit("no version in blender_manifest.toml")


def build(out_dir: str) -> str:
    cli = blender_ext_cli()
    subprocess.run([sys.executable, cli, "validate", ROOT], check=True)
    os.makedirs(out_dir, exist_ok=True)
    target = os.path.join(os.path.abspath(out_dir), f"glossy_planes-{version()}.zip")
    subprocess.run([sys.executable, cli, "build", "--source-dir", ROOT, "--output-filepath", target],
                   check=True)
    return target


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=os.path.join(ROOT, "dist"))
    print(build(ap.parse_args().out))
