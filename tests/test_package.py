"""Packaging reproduces from nothing: every locked wheel is fetched as exactly that file,
into an empty folder, whatever other files its release publishes for the same platform."""
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tools"))
import package  # noqa: E402


def smallest_per_platform():
    """The lock's smallest release per platform by name (kiwisolver's macOS arm64 file is
    the one a universal2 sibling used to displace), one pure-Python wheel as well."""
    wheels = package.read_lock()
    picks = []
    for plat in list(package.PLATFORM_TAGS) + ["any"]:
        mine = [w for w in wheels if w.platform == plat]
        kiwi = [w for w in mine if w.name == "kiwisolver"]
        picks.append((kiwi or sorted(mine, key=lambda w: w.name))[0])
    return picks


@pytest.mark.parametrize("wheel", smallest_per_platform(), ids=lambda w: w.platform)
def test_fetch_into_an_empty_folder_gets_the_locked_file(wheel, tmp_path):
    package.fetch([wheel], progress=lambda m: None, dest=str(tmp_path))
    assert sorted(os.listdir(tmp_path)) == [wheel.file]
    assert package.sha256_of(str(tmp_path / wheel.file)) == wheel.sha256


def test_fetch_refuses_a_wrong_hash(tmp_path):
    """Negative control: a lock entry whose sha256 does not match the file fails."""
    w = smallest_per_platform()[0]
    forged = package.Wheel(w.file, w.name, w.version, "0" * 64, w.platform, w.python)
    with pytest.raises(SystemExit, match="sha256"):
        package.fetch([forged], progress=lambda m: None, dest=str(tmp_path))
