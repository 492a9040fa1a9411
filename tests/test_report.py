"""core.report: files, shapes and the equal-error speed-up (no bpy, no mitsuba)."""
import csv
import json
import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from core import metrics, report  # noqa: E402
from core.report import Run  # noqa: E402


def _run(method, setting, seconds, flip, relmse=None, **extra):
    relmse = flip * 0.5 if relmse is None else relmse
    return Run(method, setting, seconds, rmse=flip * 0.2, relmse=relmse, psnr=30.0, ssim=0.9,
               flip=flip, extra=extra)


def _runs():
    return [
        _run("glossy_planes", "d_pix=4", 0.05, 0.12, image="gp_dpix4.png", flip_reflector=0.2),
        _run("glossy_planes", "d_pix=1", 0.4, 0.05, image="gp_dpix1.png", flip_reflector=0.09),
        _run("glossy_planes", "d_pix=2", 0.15, 0.08, image="gp_dpix2.png", flip_reflector=0.12),
        _run("mitsuba", "spp=1", 1.0, 0.4),
        _run("mitsuba", "spp=16", 10.0, 0.1),
        _run("mitsuba", "spp=256", 100.0, 0.025, peak_memory_mb=812.5),
        _run("cycles", "spp=8", 3.0, 0.3),
        _run("cycles", "spp=128", 30.0, float("nan")),      # a failed metric survives as null
    ]


META = {"scene": "test scene", "resolution": [64, 48], "reference_spp": 4096,
        "reference_noise_relmse": 1.5e-4, "reference_image": "reference.png"}


def test_write_report_files(tmp_path):
    paths = report.write_report(tmp_path / "out", _runs(), META)
    assert set(paths) == {"json", "md", "csv", "png"}
    for p in paths.values():
        assert os.path.isfile(p) and os.path.getsize(p) > 0

    doc = json.load(open(paths["json"]))             # strict JSON (no NaN tokens)
    assert doc["meta"]["reference_spp"] == 4096
    assert len(doc["runs"]) == 8
    for r in doc["runs"]:
        assert {"method", "setting", "seconds", "rmse", "relmse", "psnr", "flip", "ssim"} <= set(r)
    assert doc["runs"][0]["flip_reflector"] == 0.2 and doc["runs"][0]["image"] == "gp_dpix4.png"
    assert doc["runs"][7]["flip"] is None
    assert "NaN" not in open(paths["json"]).read()

    rows = list(csv.DictReader(open(paths["csv"], newline="")))
    assert len(rows) == 8
    assert rows[3]["method"] == "mitsuba" and float(rows[3]["seconds"]) == 1.0
    assert rows[5]["peak_memory_mb"] == "812.5" and rows[0]["peak_memory_mb"] == ""

    md = open(paths["md"]).read()
    for s in ("## glossy_planes", "## mitsuba", "## cycles", "reference_spp", "4096",
              "[gp_dpix1.png](gp_dpix1.png)", "[reference.png](reference.png)",
              "error_vs_time.png", "Equal-error speed-up"):
        assert s in md, s
    # per-method table sorted by time: d_pix=4 (0.05 s) before d_pix=2 (0.15 s)
    assert md.index("d_pix=4") < md.index("d_pix=2") < md.index("d_pix=1")

    from PIL import Image
    with Image.open(paths["png"]) as im:
        assert im.size == report.PLOT_SIZE_PX
        px = np.asarray(im.convert("RGB"))
    assert px.std() > 5                                # not blank


def test_run_from_metrics_and_clash():
    ref = np.full((16, 16, 3), 0.5, np.float32)
    m = metrics.all_metrics(ref + 0.1, ref, mask=np.ones((16, 16), bool), return_maps=True)
    r = Run.from_metrics("glossy_planes", "d_pix=1", 0.2, m, image="x.png")
    assert r.rmse == pytest.approx(0.1, rel=1e-5) and r.extra["image"] == "x.png"
    assert "flip_reflector" in r.extra and "flip_map" not in r.extra
    assert set(r.to_dict()) >= set(report.CORE_FIELDS)
    with pytest.raises(ValueError):
        Run("a", "b", 1.0, 0, 0, 0, 0, 0, extra={"flip": 1.0})


def test_equal_error_speedup_hand_computed():
    other = [_run("mitsuba", "spp=1", 1.0, 0.4),
             _run("mitsuba", "spp=256", 100.0, 0.025),     # given out of order on purpose
             _run("mitsuba", "spp=16", 10.0, 0.1)]
    ours = _run("glossy_planes", "x", 0.5, 0.05)
    # 0.05 lies between (10 s, 0.1) and (100 s, 0.025): log-fraction ln2/ln4 = 1/2,
    # so T = 10^(1 + 1/2) = 31.623 s and the speed-up is 31.623 / 0.5 = 63.246
    s = report.equal_error_speedup(ours, other)
    assert s == pytest.approx(10 ** 1.5 / 0.5, rel=1e-9)
    # exactly on a measured point
    assert report.equal_error_speedup(_run("glossy_planes", "y", 2.0, 0.1), other) == pytest.approx(5.0)
    # another metric (relmse = flip / 2 here): same geometry
    assert report.equal_error_speedup(ours, other, metric="relmse") == pytest.approx(10 ** 1.5 / 0.5)


def test_equal_error_speedup_out_of_range_is_none():
    other = [_run("mitsuba", "spp=1", 1.0, 0.4), _run("mitsuba", "spp=16", 10.0, 0.1)]
    assert report.equal_error_speedup(_run("glossy_planes", "x", 0.5, 0.01), other) is None  # never reached
    assert report.equal_error_speedup(_run("glossy_planes", "x", 0.5, 0.9), other) is None   # before its fastest
    assert report.equal_error_speedup(_run("glossy_planes", "x", 0.5, float("nan")), other) is None
    assert report.equal_error_speedup(_run("glossy_planes", "x", 0.5, 0.2), []) is None
    with pytest.raises(ValueError):
        report.equal_error_speedup(_run("glossy_planes", "x", 0.5, 0.2), other, metric="psnr")
    with pytest.raises(ValueError):
        report.equal_error_speedup(_run("glossy_planes", "x", 0.5, 0.2),
                                   other + [_run("cycles", "spp=1", 1.0, 0.3)])


def test_equal_error_speedup_non_monotonic_uses_first_crossing():
    other = [_run("m", "a", 1.0, 0.4), _run("m", "b", 10.0, 0.1), _run("m", "c", 100.0, 0.3),
             _run("m", "d", 1000.0, 0.01)]
    ours = _run("glossy_planes", "x", 1.0, 0.2)
    # first crossing of 0.2 is between (1, 0.4) and (10, 0.1): fraction ln2/ln4 = 1/2 -> 10^0.5
    assert report.equal_error_speedup(ours, other) == pytest.approx(10 ** 0.5)


def test_report_with_no_positive_errors(tmp_path):
    runs = [_run("glossy_planes", "a", 0.1, 0.0, relmse=0.0)]
    paths = report.write_report(tmp_path, runs, {})
    assert os.path.getsize(paths["png"]) > 0


# --------------------------------------------------------------------------- nothing lost

def _sweep(tmp_path, mitsuba):
    """core.comparison.run over two presets and three spp with stand-in renderers."""
    from core import comparison
    rng = np.random.default_rng(0)
    ref = rng.random((24, 32, 3)).astype(np.float32)
    fast = lambda name: (ref * (0.9 if name == "draft" else 0.97), {"total_seconds": 0.01})  # noqa: E731
    return comparison.run(str(tmp_path), ref, fast, ["draft", "default"], mitsuba, [1, 2, 4],
                          {"scene": "s"}, repeats=1)


def test_failed_render_keeps_what_was_measured(tmp_path):
    def mitsuba(spp, seed):
        if spp == 4:
            raise RuntimeError("JIT out of memory")
        return np.zeros((24, 32, 3), np.float32)
    with pytest.raises(report.ReportIncomplete, match="mitsuba spp=4.*JIT out of memory") as info:
        _sweep(tmp_path, mitsuba)
    data = json.loads((tmp_path / "report.json").read_text())
    assert [r["setting"] for r in data["runs"]] == ["draft", "default", "spp=1", "spp=2"]
    assert data["meta"]["failed_steps"] == info.value.failures
    for name in ("error_vs_time.csv", "error_vs_time.png", "report.md", "side_by_side.png",
                 "images/reference.png", "images/glossy_planes_default.png"):
        assert (tmp_path / name).stat().st_size > 0, name


def test_failed_plot_keeps_the_numbers(tmp_path, monkeypatch):
    def broken(*a, **k):
        raise ImportError("No module named 'matplotlib'")
    monkeypatch.setattr(report, "plot_error_vs_time", broken)
    with pytest.raises(report.ReportIncomplete, match="plot.*matplotlib") as info:
        _sweep(tmp_path, lambda spp, seed: np.zeros((24, 32, 3), np.float32))
    assert "png" not in info.value.paths and not (tmp_path / "error_vs_time.png").exists()
    data = json.loads((tmp_path / "report.json").read_text())
    assert len(data["runs"]) == 5 and data["meta"]["failed_steps"] == info.value.failures
    assert len((tmp_path / "error_vs_time.csv").read_text().splitlines()) == 6
    assert "error vs time" not in (tmp_path / "report.md").read_text()


def test_sweep_check_flags_a_sweep_that_stops_improving(tmp_path):
    """Issue 9: an error that does not fall from draft to high is a systematic error (the
    sunk cube's FLIP stayed at 0.034 at every preset); the report must say so."""
    def sweep(flips, relmses):
        return [_run("glossy_planes", s, 0.1 * (i + 1), f, relmse=r)
                for i, (s, f, r) in enumerate(zip(("draft", "low", "default", "high"), flips, relmses))]
    good = report.sweep_check(sweep([0.04, 0.02, 0.01, 0.007], [4e-3, 2e-3, 5e-4, 2e-4]))
    assert good["flags"] == [] and good["settings"] == ["draft", "low", "default", "high"]
    flat = report.sweep_check(sweep([0.034, 0.0345, 0.034, 0.0338], [4e-3, 2e-3, 5e-4, 2e-4]))
    assert [(s["metric"], s["from"], s["to"]) for s in flat["stalled"]] == [
        ("flip", "draft", "low"), ("flip", "low", "default"), ("flip", "default", "high")]
    assert "rises" in flat["flags"][0] and "stops improving" in flat["flags"][1]
    # relMSE rising at the last step is caught too
    up = report.sweep_check(sweep([0.04, 0.02, 0.01, 0.007], [4e-3, 2e-3, 5e-4, 6e-4]))
    assert [(s["metric"], s["to"]) for s in up["stalled"]] == [("relmse", "high")]
    # at the reference's own noise floor a sweep may level out without a flag
    floor = report.sweep_check(sweep([0.04, 0.02, 0.0041, 0.0040], [4e-3, 2e-3, 5e-4, 2e-4]),
                               noise={"flip": 0.0025, "relmse": 1e-5})
    assert floor["flags"] == []
    # other methods and our other modes are not part of the sweep
    mixed = sweep([0.04, 0.02, 0.01, 0.007], [4e-3, 2e-3, 5e-4, 2e-4]) + [
        _run("glossy_planes_multipass", "multipass", 0.5, 0.5), _run("mitsuba", "spp=1", 0.1, 0.9)]
    assert report.sweep_check(mixed)["flags"] == []

    paths = report.write_report(tmp_path, sweep([0.034, 0.0345, 0.034, 0.0338], [4e-3, 2e-3, 5e-4, 2e-4]),
                                dict(META, reference_noise={"flip": 0.002, "relmse": 1e-5}))
    doc = json.load(open(paths["json"]))
    assert len(doc["sweep"]["flags"]) == 3 and doc["sweep"]["stalled"][0]["before"] == 0.034
    md = open(paths["md"]).read()
    assert "## Preset sweep" in md and md.count("**Warning:**") == 3
    ok = report.write_report(tmp_path / "ok", sweep([0.04, 0.02, 0.01, 0.007], [4e-3, 2e-3, 5e-4, 2e-4]), META)
    assert "fall at every step of draft → low → default → high" in open(ok["md"]).read()


def test_failed_render_and_plot_both_reach_the_json(tmp_path, monkeypatch):
    """An earlier failure and a failed plot are both named in report.json."""
    def broken(*a, **k):
        raise ImportError("No module named 'matplotlib'")
    monkeypatch.setattr(report, "plot_error_vs_time", broken)

    def mitsuba(spp, seed):
        if spp == 2:
            raise RuntimeError("JIT out of memory")
        return np.zeros((24, 32, 3), np.float32)
    with pytest.raises(report.ReportIncomplete) as info:
        _sweep(tmp_path, mitsuba)
    assert len(info.value.failures) == 2
    data = json.loads((tmp_path / "report.json").read_text())
    assert data["meta"]["failed_steps"] == info.value.failures
    assert "plot" in data["meta"]["failed_steps"][1] and "spp=2" in data["meta"]["failed_steps"][0]


def test_report_reads_as_a_newcomer_needs(tmp_path):
    """Our rows in sweep order (draft before low, though low ran faster here), the presets'
    values as a table, what a speed-up below 1× means, and a warning where the reference's
    own noise is a large share of our error (40 % on a 128² run with a 256-spp reference)."""
    runs = [_run("glossy_planes", "low", 0.05, 0.020), _run("glossy_planes", "draft", 0.08, 0.025),
            _run("glossy_planes", "high", 0.40, 0.005), _run("mitsuba", "spp=1", 0.1, 0.05),
            _run("mitsuba", "spp=64", 5.0, 0.006)]
    meta = dict(META, reference_noise={"flip": 0.002, "relmse": 1e-5})
    md = open(report.write_report(tmp_path, runs, meta)["md"], encoding="utf-8").read()
    ours = md[md.index("## glossy_planes"):md.index("## mitsuba")]
    assert ours.index("| draft |") < ours.index("| low |") < ours.index("| high |")
    assert "## Presets" in md and "| draft | 16 | 4 | 5 | 8 | FUSED | no | 2 |" in md
    assert "below 1× the other method does" in md
    warnings = [l for l in md.splitlines() if "reference's own noise" in l]
    assert len(warnings) == 1 and "at high" in warnings[0] and "40 %" in warnings[0]
