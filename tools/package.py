"""Build the extension zips with Blender's own extension CLI (from the bpy wheel), one per
platform, each carrying the Python wheels the add-on needs for every supported Python.

    python tools/package.py lock                         # resolve the pins, write wheels.lock.json
    python tools/package.py build --out dist             # every platform
    python tools/package.py build --out dist --platforms linux-x64
    python tools/package.py table                        # the README's table of wheels

`build` downloads the wheels named in `wheels.lock.json` into `wheels/` (once; a file already
there is reused), checks every file's sha256 against the lock, and fails on any mismatch.
The manifest's `wheels = [...]` and `platforms = [...]` are generated from the lock by
`lock`, so the two cannot drift apart; a build for fewer platforms rewrites them in a staged
copy of the source, never in the checkout.

Large wheels are not committed: `wheels/` is ignored by git. Stock Blender already ships
numpy (and requests, zstandard), so those are never bundled.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from typing import Dict, List, Sequence

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LOCK = os.path.join(ROOT, "wheels.lock.json")
WHEELS = os.path.join(ROOT, "wheels")
MANIFEST = os.path.join(ROOT, "blender_manifest.toml")
sys.path.insert(0, ROOT)
from core.files import sha256_of  # noqa: E402  (the add-on's own helper, no bpy)

#: What the add-on imports that stock Blender lacks: the top-level pins, and what each is for.
REQUIREMENTS = {
    "mitsuba==3.9.1": "the Mitsuba 3 ground truth (export renders, compare)",
    "flip-evaluator==1.7": "the FLIP error metric of the comparison",
    "matplotlib==3.11.2": "the error-against-time plot of the comparison",
    "pillow==13.0.0": "report images: PNG strips and error maps (also needed by matplotlib)",
}
#: Pulled in by the pins above; what each is for, for the README.
DEPENDENCIES = {
    "drjit": "Mitsuba's JIT compiler and array library",
    "contourpy": "matplotlib", "cycler": "matplotlib", "fonttools": "matplotlib",
    "kiwisolver": "matplotlib", "packaging": "matplotlib", "pyparsing": "matplotlib",
    "python-dateutil": "matplotlib", "six": "python-dateutil", "tzdata": "python-dateutil",
}
#: Modules every Blender's Python has: never bundled (Blender's numpy is the one to use).
STOCK_DISTRIBUTIONS = {"numpy", "requests", "zstandard", "cython", "certifi", "idna",
                       "urllib3", "charset-normalizer"}
#: Blender's Pythons: 4.5 LTS and 5.0 run CPython 3.11, 5.1 and later 3.13.
PYTHONS = ("3.11", "3.13")
#: Blender platform → the wheel platform tags pip may pick for it. macOS x64 is left out:
#: mitsuba 3.9.1 publishes no x86_64 macOS wheel.
PLATFORM_TAGS = {
    "linux-x64": ("manylinux_2_17_x86_64", "manylinux2014_x86_64", "manylinux_2_27_x86_64",
                  "manylinux_2_28_x86_64"),
    "windows-x64": ("win_amd64",),
    "macos-arm64": ("macosx_11_0_arm64", "macosx_12_0_arm64", "macosx_13_0_arm64",
                    "macosx_14_0_arm64", "macosx_10_9_universal2"),
}
MANIFEST_BEGIN = "# BEGIN wheels (generated from wheels.lock.json by tools/package.py lock)"
MANIFEST_END = "# END wheels"


@dataclass(frozen=True)
class Wheel:
    """One locked wheel file. platform 'any' and python 'any' for pure-Python wheels."""
    file: str
    name: str
    version: str
    sha256: str
    platform: str
    python: str

    @property
    def path(self) -> str:
        return os.path.join(WHEELS, self.file)


def _normal(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def parse_wheel_name(filename: str):
    """(distribution, version, python tag, abi tag, platform tag) of a wheel file name."""
    parts = filename[:-4].split("-")
    if not filename.endswith(".whl") or len(parts) not in (5, 6):
        raise ValueError(f"not a wheel file name: {filename}")
    return parts[0], parts[1], parts[-3], parts[-2], parts[-1]


def read_lock(path: str = LOCK) -> List[Wheel]:
    with open(path, encoding="utf-8") as f:
        data = json.load(f)
    return [Wheel(**w) for w in data["wheels"]]


def purpose(name: str) -> str:
    n = _normal(name)
    for pin, why in REQUIREMENTS.items():
        if _normal(pin.split("==")[0]) == n:
            return why
    return DEPENDENCIES.get(n, "")


# --------------------------------------------------------------------------- pip


def _pip_download(dest: str, pins: Sequence[str], platform_tags: Sequence[str], python: str,
                  deps: bool, abis: Sequence[str] = ()) -> None:
    cmd = [sys.executable, "-m", "pip", "download", "-q", "--only-binary=:all:", "-d", dest,
           "--implementation", "cp"]
    if python != "any":
        cmd += ["--python-version", python]
    for tag in platform_tags:
        cmd += ["--platform", tag]
    for tag in abis:
        cmd += ["--abi", tag]
    if not deps:
        cmd.append("--no-deps")
    proc = subprocess.run(cmd + list(pins), capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"pip download failed for {' '.join(pins)} ({python}, {platform_tags[:1]}):\n"
                         + proc.stderr[-2000:])


def lock() -> List[Wheel]:
    """Resolve REQUIREMENTS for every platform and Python; write the lock and the manifest."""
    found: Dict[str, Wheel] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for plat, tags in PLATFORM_TAGS.items():
            for py in PYTHONS:
                dest = os.path.join(tmp, f"{plat}-{py}")
                print(f"resolving {plat} / CPython {py}", flush=True)
                _pip_download(dest, list(REQUIREMENTS), tags, py, deps=True)
                for fn in sorted(os.listdir(dest)):
                    name, version, py_tag, _abi, plat_tag = parse_wheel_name(fn)
                    if _normal(name) in STOCK_DISTRIBUTIONS or fn in found:
                        continue
                    pure = plat_tag == "any"
                    found[fn] = Wheel(fn, _normal(name), version, sha256_of(os.path.join(dest, fn)),
                                      "any" if pure else plat, "any" if pure else py)
                    os.makedirs(WHEELS, exist_ok=True)
                    shutil.copy2(os.path.join(dest, fn), os.path.join(WHEELS, fn))
    wheels = sorted(found.values(), key=lambda w: (w.name, w.platform, w.python))
    with open(LOCK, "w", encoding="utf-8") as f:
        json.dump({"requirements": list(REQUIREMENTS), "pythons": list(PYTHONS),
                   "platforms": list(PLATFORM_TAGS), "wheels": [w.__dict__ for w in wheels]},
                  f, indent=1)
        f.write("\n")
    write_manifest_wheels(MANIFEST, wheels, list(PLATFORM_TAGS))
    return wheels


# --------------------------------------------------------------------------- manifest


def manifest_block(wheels: Sequence[Wheel], platforms: Sequence[str]) -> str:
    lines = [MANIFEST_BEGIN, "platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]",
             "wheels = ["]
    lines += [f'  "./wheels/{w.file}",' for w in wheels]
    lines += ["]", MANIFEST_END]
    return "\n".join(lines)


def write_manifest_wheels(path: str, wheels: Sequence[Wheel], platforms: Sequence[str]) -> None:
    with open(path, encoding="utf-8") as f:
        text = f.read()
    block = manifest_block(wheels, platforms)
    pattern = re.compile(re.escape(MANIFEST_BEGIN) + r".*?" + re.escape(MANIFEST_END), re.S)
    if pattern.search(text):
        text = pattern.sub(lambda _m: block, text)
    else:  # top-level keys must come before the first [table]
        head, sep, tail = text.partition("\n[")
        text = head.rstrip("\n") + "\n\n" + block + "\n" + sep + tail
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)


def manifest_wheel_files(path: str = MANIFEST) -> List[str]:
    with open(path, encoding="utf-8") as f:
        return re.findall(r'"\./wheels/([^"]+\.whl)"', f.read())


# --------------------------------------------------------------------------- fetch + build


def wheels_for(platforms: Sequence[str], wheels: Sequence[Wheel] = ()) -> List[Wheel]:
    wheels = list(wheels) or read_lock()
    unknown = set(platforms) - set(PLATFORM_TAGS)
    if unknown:
        raise SystemExit(f"unknown platform(s) {sorted(unknown)}; known: {list(PLATFORM_TAGS)}")
    return [w for w in wheels if w.platform == "any" or w.platform in platforms]


def _download_exact(w: Wheel, dest: str) -> None:
    """Fetch exactly the locked file into dest: pip is given that file's own Python, ABI and
    platform tags and no others, so no other file of the release is a candidate (with a
    platform's whole tag set pip picked, say, a universal2 wheel over the locked arm64 one)."""
    _name, _ver, py_tags, abi_tags, plat_tags = parse_wheel_name(w.file)
    pythons = sorted({f"{t[2]}.{t[3:]}" for t in py_tags.split(".") if t.startswith("cp") and len(t) > 3})
    python = pythons[0] if pythons else PYTHONS[0]
    plats = [] if plat_tags == "any" else plat_tags.split(".")
    abis = [] if abi_tags == "none" else abi_tags.split(".")
    with tempfile.TemporaryDirectory() as tmp:
        _pip_download(tmp, [f"{w.name}=={w.version}"], plats, python, deps=False, abis=abis)
        src = os.path.join(tmp, w.file)
        if not os.path.exists(src):
            raise SystemExit(f"pip did not fetch {w.file} (got {sorted(os.listdir(tmp))})")
        if sha256_of(src) != w.sha256:
            raise SystemExit(f"sha256 mismatch against wheels.lock.json: {w.file}")
        shutil.move(src, os.path.join(dest, w.file))


def fetch(wheels: Sequence[Wheel], progress=print, dest: str = WHEELS) -> None:
    """Download every locked wheel that is missing from dest, one file at a time, then check
    every sha256 against the lock."""
    os.makedirs(dest, exist_ok=True)
    missing = [w for w in wheels if not (os.path.exists(os.path.join(dest, w.file))
                                         and sha256_of(os.path.join(dest, w.file)) == w.sha256)]
    for i, w in enumerate(missing):
        progress(f"downloading wheel {i + 1}/{len(missing)}: {w.file}")
        _download_exact(w, dest)
    bad = [w.file for w in wheels if sha256_of(os.path.join(dest, w.file)) != w.sha256]
    if bad:
        raise SystemExit(f"sha256 mismatch against wheels.lock.json: {bad}")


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
    with open(MANIFEST, encoding="utf-8") as f:
        for line in f:
            if line.startswith("version"):
                return line.split("=", 1)[1].strip().strip('"')
    raise SystemExit("no version in blender_manifest.toml")


_STAGE_IGNORE = shutil.ignore_patterns(".git", ".venv", ".cache", "build", "dist", "wheels",
                                       "demo_out", "bench_out", "__pycache__", ".pytest_cache",
                                       "*.zip")


def zip_name(platform: str) -> str:
    return f"glossy_planes-{version()}-{platform.replace('-', '_')}.zip"


def build(out_dir: str, platforms: Sequence[str] = tuple(PLATFORM_TAGS), progress=print) -> List[str]:
    """Validate and build one zip per platform into out_dir; returns their paths."""
    platforms = list(platforms)
    wheels = wheels_for(platforms)
    fetch(wheels, progress)
    cli = blender_ext_cli()
    out_dir = os.path.abspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        stage = os.path.join(tmp, "glossy_planes")
        shutil.copytree(ROOT, stage, ignore=_STAGE_IGNORE)
        os.makedirs(os.path.join(stage, "wheels"))
        for w in wheels:
            dst = os.path.join(stage, "wheels", w.file)
            try:
                os.link(w.path, dst)
            except OSError:
                shutil.copy2(w.path, dst)
        write_manifest_wheels(os.path.join(stage, "blender_manifest.toml"), wheels, platforms)
        subprocess.run([sys.executable, cli, "validate", stage], check=True)
        progress(f"building {', '.join(platforms)}")
        subprocess.run([sys.executable, cli, "build", "--source-dir", stage, "--output-dir", out_dir,
                        "--split-platforms"], check=True, stdout=subprocess.DEVNULL)
    paths = [os.path.join(out_dir, zip_name(p)) for p in platforms]
    missing = [p for p in paths if not os.path.exists(p)]
    if missing:
        raise SystemExit(f"the extension CLI did not write {missing} (found {os.listdir(out_dir)})")
    host = host_platform()
    if host in platforms:
        # The name scripts install from (glossy_planes-<version>.zip): this machine's zip.
        generic = os.path.join(out_dir, f"glossy_planes-{version()}.zip")
        if os.path.exists(generic):
            os.remove(generic)
        try:
            os.link(paths[platforms.index(host)], generic)
        except OSError:
            shutil.copy2(paths[platforms.index(host)], generic)
    return paths


def host_platform() -> str:
    """This machine's Blender platform name (linux-x64, windows-x64, macos-arm64, ...)."""
    import platform
    system = {"Linux": "linux", "Windows": "windows", "Darwin": "macos"}.get(platform.system(), "")
    machine = {"x86_64": "x64", "AMD64": "x64", "arm64": "arm64", "aarch64": "arm64"}.get(platform.machine(), "")
    return f"{system}-{machine}"


def wheel_table(wheels: Sequence[Wheel] = ()) -> str:
    """The README's table: each locked distribution, what it is for, and the MiB it adds to
    each platform's zip (both Pythons together). The wheels must have been fetched."""
    wheels = list(wheels) or read_lock()
    size: Dict[str, Dict[str, float]] = {}
    versions: Dict[str, set] = {}
    for w in wheels:
        for plat in (PLATFORM_TAGS if w.platform == "any" else [w.platform]):
            size.setdefault(w.name, {}).setdefault(plat, 0.0)
            size[w.name][plat] += os.path.getsize(w.path) / 2**20
        versions.setdefault(w.name, set()).add(w.version)
    from core.report import md_table
    rows = [[name, ", ".join(sorted(versions[name])), purpose(name)]
            + [f"{size[name].get(p, 0.0):.1f}" for p in PLATFORM_TAGS]
            for name in sorted(size, key=lambda n: -size[n].get("linux-x64", 0.0))]
    return "\n".join(md_table(["wheel", "version", "for", *PLATFORM_TAGS], rows))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd")
    sub.add_parser("lock", help="resolve the pins for every platform and Python; write the lock")
    b = sub.add_parser("build", help="download the locked wheels and build the zips")
    b.add_argument("--out", default=os.path.join(ROOT, "dist"))
    b.add_argument("--platforms", nargs="+", default=list(PLATFORM_TAGS), choices=list(PLATFORM_TAGS))
    sub.add_parser("table", help="print the README's table of bundled wheels (fetches them)")
    args = ap.parse_args(argv)
    if args.cmd == "lock":
        print(f"{len(lock())} wheels locked in {LOCK}")
    elif args.cmd == "table":
        wheels = read_lock()
        fetch(wheels, progress=lambda m: None)
        print(wheel_table(wheels))
    else:
        for path in build(getattr(args, "out", os.path.join(ROOT, "dist")),
                          getattr(args, "platforms", list(PLATFORM_TAGS))):
            print(f"{path}  {os.path.getsize(path) / 2**20:.1f} MiB")


if __name__ == "__main__":
    main()
