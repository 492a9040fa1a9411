"""Comparison reports: report.json, report.md, error_vs_time.csv, error_vs_time.png, and the
equal-error speed-up of our renderer against another method's time/error curve.

No bpy, no mitsuba: stdlib, numpy and (lazily, Agg canvas only, no pyplot) matplotlib.

report.json:
    {"meta": {...},
     "runs": [{"method", "setting", "seconds", "rmse", "relmse", "psnr", "ssim", "flip",
               ...extra keys flattened in (e.g. flip_reflector, peak_memory_mb, image)}],
     "sweep": {"settings", "flags", "stalled"}}     (sweep_check: does our preset sweep converge?)
Non-finite floats (NaN, Inf) are written as null so the file is strict JSON.
"""
from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import dataclass, field
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence

import numpy as np

from . import presets as presets_mod

__all__ = [
    "Run",
    "OURS",
    "CORE_FIELDS",
    "write_report",
    "ReportIncomplete",
    "write_json",
    "write_csv",
    "write_markdown",
    "plot_error_vs_time",
    "equal_error_speedup",
    "sweep_check",
    "PLOT_SIZE_PX",
]

#: method name of our renderer; its points get setting labels in the plot.
OURS = "glossy_planes"

#: the fixed columns of every run, in order.
CORE_FIELDS = ("method", "setting", "seconds", "rmse", "relmse", "psnr", "ssim", "flip")

#: error_vs_time.png size in pixels (width, height); fixed figsize and dpi, no tight bbox.
PLOT_SIZE_PX = (1400, 560)
_PLOT_DPI = 100

_OTHER_COLOURS = ("C0", "C2", "C1", "C4", "C5", "C6", "C7", "C8", "C9")  # C3 (red) is ours

_IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".exr", ".pfm", ".hdr", ".tif", ".tiff")


@dataclass
class Run:
    """One timed render and its errors against the reference.

    method: 'glossy_planes', 'mitsuba', 'cycles', ...; setting: a short label of the quality
    setting ('spp=64', 'd_pix=2'); seconds: wall time of the render. extra: anything else
    (e.g. *_reflector metrics, peak memory, image file names relative to the report folder),
    flattened into the run's JSON object and CSV row."""
    method: str
    setting: str
    seconds: float
    rmse: float
    relmse: float
    psnr: float
    ssim: float
    flip: float
    extra: Dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        clash = set(self.extra) & set(CORE_FIELDS)
        if clash:
            raise ValueError(f"extra must not redefine core fields: {sorted(clash)}")

    @classmethod
    def from_metrics(cls, method: str, setting: str, seconds: float, metrics: Mapping,
                     **extra) -> "Run":
        """Build a Run from metrics.all_metrics()'s dict: the five core metrics become fields,
        the other scalar entries (e.g. *_reflector, nonfinite_pixels) go to extra, along with
        the keyword arguments. Array entries (error maps) are left out."""
        ex = {k: v for k, v in metrics.items()
              if k not in CORE_FIELDS and np.ndim(v) == 0}
        ex.update(extra)
        return cls(method, str(setting), float(seconds), float(metrics["rmse"]),
                   float(metrics["relmse"]), float(metrics["psnr"]), float(metrics["ssim"]),
                   float(metrics["flip"]), ex)

    def get(self, key: str, default=None):
        """A core field or an extra entry by name."""
        if key in CORE_FIELDS:
            return getattr(self, key)
        return self.extra.get(key, default)

    def to_dict(self) -> Dict[str, Any]:
        d = {k: getattr(self, k) for k in CORE_FIELDS}
        d.update(self.extra)
        return d


# --------------------------------------------------------------------------- helpers

def _jsonable(v):
    """numpy scalars/arrays -> Python; non-finite floats -> None (strict JSON)."""
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, os.PathLike):
        return os.fspath(v)
    return v


def _finite(x) -> bool:
    try:
        return x is not None and math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def _by_method(runs: Iterable[Run]) -> Dict[str, List[Run]]:
    """Runs grouped by method (ours first, then in order of appearance), each sorted by time."""
    groups: Dict[str, List[Run]] = {}
    for r in runs:
        groups.setdefault(r.method, []).append(r)
    order = sorted(groups, key=lambda m: (m != OURS, list(groups).index(m)))
    return {m: sorted(groups[m], key=lambda r: r.seconds) for m in order}


def _extra_keys(runs: Sequence[Run]) -> List[str]:
    keys: List[str] = []
    for r in runs:
        for k in r.extra:
            if k not in keys:
                keys.append(k)
    return keys


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if not math.isfinite(f):
            return "n/a"
        if f == 0:
            return "0"
        if abs(f) >= 1e4 or abs(f) < 1e-3:
            return f"{f:.3e}"
        return f"{f:.4g}"
    if isinstance(v, (dict, list, tuple)):
        return json.dumps(_jsonable(v))
    return str(v)


def _is_image_name(v) -> bool:
    return isinstance(v, (str, os.PathLike)) and os.fspath(v).lower().endswith(_IMAGE_EXTS)


def _md_cell(v) -> str:
    if _is_image_name(v):
        p = os.fspath(v).replace(" ", "%20")
        return f"[{os.path.basename(os.fspath(v))}]({p})"
    return _fmt(v).replace("|", "\\|")


def md_table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> List[str]:
    """The one Markdown table writer (this report, the bench, the object-count bench): a
    header, its rule, one line per row; strings are cells as given, anything else goes
    through _md_cell."""
    cell = lambda v: v if isinstance(v, str) else _md_cell(v)
    return (["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
            + ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows])


# --------------------------------------------------------------------------- speed-up

_HIGHER_IS_BETTER = ("psnr", "ssim")


def equal_error_speedup(ours: Run, other_runs: Sequence[Run], metric: str = "flip",
                        ) -> Optional[float]:
    """How many times faster `ours` reaches its error than the other method does.

    The other method's runs (one method; sorted by time here) form a curve of error against
    time. The time T it needs to reach our error e is found on the first segment where the
    curve comes down to e (e_i > e >= e_{i+1}, or a point equal to e), interpolating
    linearly in log(time) vs log(error):
        log T = log t_i + (log e_i - log e) / (log e_i - log e_{i+1}) * (log t_{i+1} - log t_i)
    and the result is T / ours.seconds (> 1: we are faster).

    Returns None when that time is not on the measured curve: the other method never gets
    down to our error (all its errors are larger), or already beats it at its fastest run
    (so T would lie left of the curve, unmeasured), or fewer than one usable point (finite,
    positive time and error) exists, or our own error is not finite and positive.
    metric: any lower-is-better field or extra key ('flip', 'relmse', 'rmse',
    'flip_reflector', ...); 'psnr'/'ssim' are rejected (higher is better)."""
    if metric in _HIGHER_IS_BETTER:
        raise ValueError(f"metric {metric!r} is higher-is-better; use e.g. 'rmse' instead of "
                         f"'psnr' and 'flip' instead of 'ssim'")
    if not (_finite(ours.seconds) and ours.seconds > 0):
        raise ValueError(f"our run has no positive time: seconds={ours.seconds}")
    methods = {r.method for r in other_runs}
    if len(methods) > 1:
        raise ValueError(f"other_runs must come from one method, got {sorted(methods)}")
    e = ours.get(metric)
    if not (_finite(e) and float(e) > 0):
        return None
    e = float(e)
    pts = sorted((float(r.seconds), float(r.get(metric))) for r in other_runs
                 if _finite(r.seconds) and r.seconds > 0 and _finite(r.get(metric))
                 and float(r.get(metric)) > 0)
    if not pts:
        return None
    t0, e0 = pts[0]
    if e0 <= e:
        # reached at the very first (fastest) point: exactly there if equal, else unmeasured
        return t0 / ours.seconds if e0 == e else None
    for (ta, ea), (tb, eb) in zip(pts, pts[1:]):
        if ea > e >= eb:
            frac = (math.log(ea) - math.log(e)) / (math.log(ea) - math.log(eb))
            t = math.exp(math.log(ta) + frac * (math.log(tb) - math.log(ta)))
            return t / ours.seconds
    return None


# --------------------------------------------------------------------------- sweep check

#: a step of our preset sweep must lower an error by more than this fraction of it to count
#: as an improvement (our renders are deterministic: what moves between presets is the
#: method's own error, not noise)
SWEEP_MIN_GAIN = 0.05

#: an error under this many times the reference's own noise is at the noise floor: a sweep
#: may level out there without a flag
SWEEP_NOISE_FLOOR = 2.0


def sweep_check(runs: Sequence[Run], noise: Optional[Mapping] = None,
                order: Optional[Sequence[str]] = None,
                metrics: Sequence[str] = ("flip", "relmse"), min_gain: float = SWEEP_MIN_GAIN,
                ) -> Dict[str, Any]:
    """Does our preset sweep converge? The runs of OURS whose setting is in `order` (the
    presets from draft to high), in that order, or with order=None all of them in the order
    given, are checked step by step: a step that does not lower an error by more than `min_gain` of
    it, while that error is above SWEEP_NOISE_FLOOR × the reference's own noise (`noise`,
    e.g. {"flip": ..., "relmse": ...}; without it every level counts), is flagged. More
    quality that buys no accuracy means what is left is a systematic error, not a setting.

    Returns {"settings": [...], "flags": [str, ...], "stalled": [{"metric", "from", "to",
    "before", "after"}, ...]}; no flags when fewer than two runs are ours."""
    ours = [r for r in runs if r.method == OURS]
    if order is not None:
        rank = {name: i for i, name in enumerate(order)}
        ours = sorted((r for r in ours if r.setting in rank), key=lambda r: rank[r.setting])
    out: Dict[str, Any] = {"settings": [r.setting for r in ours], "flags": [], "stalled": []}
    for metric in metrics:
        floor = None
        if noise and _finite(noise.get(metric)):
            floor = SWEEP_NOISE_FLOOR * float(noise[metric])
        for a, b in zip(ours, ours[1:]):
            ea, eb = a.get(metric), b.get(metric)
            if not (_finite(ea) and _finite(eb)):
                continue
            ea, eb = float(ea), float(eb)
            if floor is not None and ea <= floor:
                continue
            if eb < ea * (1.0 - min_gain):
                continue
            out["stalled"].append({"metric": metric, "from": a.setting, "to": b.setting,
                                   "before": ea, "after": eb})
            verb = "rises" if eb > ea else "stops improving"
            out["flags"].append(
                f"{metric} {verb} from {a.setting} to {b.setting} ({_fmt(ea)} → {_fmt(eb)})"
                + (f", above the reference's noise floor {_fmt(floor)}" if floor is not None else "")
                + ": a systematic error, not a quality setting")
    return out


# --------------------------------------------------------------------------- writers

def write_json(path, runs: Sequence[Run], meta: Mapping, sweep: Optional[Mapping] = None) -> str:
    doc = {"meta": _jsonable(dict(meta)), "runs": [_jsonable(r.to_dict()) for r in runs]}
    if sweep is not None:
        doc["sweep"] = _jsonable(dict(sweep))
    with open(path, "w", encoding="utf-8") as f:
        json.dump(doc, f, indent=2, allow_nan=False)
        f.write("\n")
    return os.fspath(path)


def write_csv(path, runs: Sequence[Run]) -> str:
    """One header row, then one row per run: the core fields, then every extra key seen
    (blank where a run lacks it). Floats in repr precision; NaN/Inf as empty cells."""
    extra = _extra_keys(runs)
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(list(CORE_FIELDS) + extra)
        for r in runs:
            row = []
            for k in list(CORE_FIELDS) + extra:
                v = _jsonable(r.get(k))
                if v is None:
                    row.append("")
                elif isinstance(v, (dict, list)):
                    row.append(json.dumps(v))
                else:
                    row.append(v)
            w.writerow(row)
    return os.fspath(path)


def _speedup_table(groups: Dict[str, List[Run]], metric: str) -> List[str]:
    others = [m for m in groups if not m.startswith(OURS)]
    if OURS not in groups or not others:
        return []
    lines = [f"## Equal-error speed-up ({metric})", "",
             f"Time the other method needs to reach our {metric} (log-log interpolation "
             f"along its curve) divided by our time: above 1× we reach that error sooner, "
             f"below 1× the other method does (it is faster at our error). Blank = not "
             f"reached within its measured range.", "",
             ]
    rows = []
    for r in groups[OURS]:
        cells = []
        for m in others:
            s = equal_error_speedup(r, groups[m], metric)
            cells.append("" if s is None else f"{s:.3g}x")
        rows.append([_md_cell(r.setting), _fmt(r.seconds), _fmt(r.get(metric))] + cells)
    return lines + md_table(["setting", "seconds", metric] + others, rows) + [""]


#: Warn where the reference's own noise is more than this share of one of our errors.
NOISE_WARN_SHARE = 0.25


def _noise_warnings(ours: Sequence[Run], noise: Optional[Mapping]) -> List[str]:
    """A warning for each of our runs whose FLIP the reference's own noise (its FLIP against
    a second seed) makes up a large share of: that figure measures the reference as much."""
    if not noise or not _finite(noise.get("flip")):
        return []
    out = []
    for r in ours:
        f = r.get("flip")
        if _finite(f) and f > 0 and float(noise["flip"]) > NOISE_WARN_SHARE * float(f):
            out.append(f"- **Warning:** the reference's own noise (FLIP {_fmt(noise['flip'])} "
                       f"against a second seed) is {100 * float(noise['flip']) / float(f):.0f} % of "
                       f"our FLIP at {r.setting} ({_fmt(f)}): render the reference with more "
                       "samples (reference_spp) before reading that figure.")
    return out + ([""] if out else [])


def _preset_table(settings: Sequence[str]) -> List[str]:
    """The presets our runs used, with their values in the units the properties take."""
    used = [n for n in presets_mod.names() if n in set(settings)]
    if not used:
        return []
    rows = [[n, f"{p.d_pix:g}", f"{p.psi_pixels:g}", str(p.max_rays), str(p.max_planes), p.mode,
             "yes" if p.per_vertex else "no", str(p.supersample)]
            for n, p in ((n, presets_mod.PRESETS[n]) for n in used)]
    return ["## Presets", ""] + md_table(
        ["preset", "plane spacing (px)", "ray footprint (px)", "max rays", "max planes", "mode",
         "per-vertex", "antialiasing (≥ k² samples)"], rows) + [""]


def write_markdown(path, runs: Sequence[Run], meta: Mapping, plot_name: Optional[str] = None,
                   csv_name: Optional[str] = None, sweep: Optional[Mapping] = None) -> str:
    """report.md: the meta as a list (image file names as links), the plot, one table per
    method sorted by time (extra columns included; image file names become links), and the
    equal-error speed-up of each of our runs against each other method."""
    groups = _by_method(runs)
    lines = ["# Glossy Planes comparison report", ""]
    if meta:
        lines += ["## Setup", ""]
        for k, v in meta.items():
            if _is_image_name(v):
                lines.append(f"- **{k}**: {_md_cell(v)}")
            elif isinstance(v, (dict, list, tuple)):
                lines.append(f"- **{k}**: `{_fmt(v)}`")
            else:
                lines.append(f"- **{k}**: {_fmt(v)}")
        lines.append("")
    if sweep is not None and len(sweep.get("settings", [])) > 1:
        lines += ["## Preset sweep", ""]
        if sweep.get("flags"):
            lines += [f"- **Warning:** {f}" for f in sweep["flags"]] + [""]
        else:
            lines += [f"FLIP and relMSE fall at every step of {' → '.join(sweep['settings'])}.", ""]
    lines += _noise_warnings(groups.get(OURS, []), (meta or {}).get("reference_noise"))
    lines += _preset_table([r.setting for r in groups.get(OURS, [])])
    if plot_name:
        lines += [f"![error vs time]({plot_name})", ""]
    if csv_name:
        lines += [f"Raw numbers: [{csv_name}]({csv_name})", ""]
    for method, rs in groups.items():
        if method == OURS:                      # draft → high, as the sweep runs
            rank = {name: i for i, name in enumerate(presets_mod.names())}
            rs = sorted(rs, key=lambda r: (rank.get(r.setting, len(rank)), r.seconds))
        extra = _extra_keys(rs)
        cols = ["setting", "seconds", "flip", "relmse", "rmse", "psnr", "ssim"] + extra
        lines += [f"## {method}", ""] + md_table(cols, [[_md_cell(r.get(c)) for c in cols] for r in rs])
        lines.append("")
    lines += _speedup_table(groups, "flip")
    with open(path, "w", encoding="utf-8") as f:
        f.write("\n".join(lines).rstrip() + "\n")
    return os.fspath(path)


def plot_error_vs_time(path, runs: Sequence[Run], title: Optional[str] = None,
                       metrics: Sequence[str] = ("flip", "relmse")) -> str:
    """error_vs_time.png: one log-log panel per metric (x = seconds, y = error), one curve
    per method sorted by time, our (glossy_planes) points labelled with their settings.
    Points whose time or error is not finite and positive cannot sit on a log axis and are
    left out. Size is PLOT_SIZE_PX for two panels."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    groups = _by_method(runs)
    fig = Figure(figsize=(PLOT_SIZE_PX[0] / _PLOT_DPI * len(metrics) / 2, PLOT_SIZE_PX[1] / _PLOT_DPI),
                 dpi=_PLOT_DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(metrics), squeeze=False)[0]
    markers = "os^DvP*X"
    labels = {"flip": "FLIP (mean, lower is better)", "relmse": "relMSE (lower is better)",
              "rmse": "RMSE"}
    for ax, metric in zip(axes, metrics):
        plotted = False
        for i, (method, rs) in enumerate(groups.items()):
            pts = [(r.seconds, float(r.get(metric)), r.setting) for r in rs
                   if _finite(r.seconds) and r.seconds > 0 and _finite(r.get(metric))
                   and float(r.get(metric)) > 0]
            if not pts:
                continue
            xs, ys, names = zip(*pts)
            ours = method.startswith(OURS)
            main = method == OURS
            ax.plot(xs, ys, marker=markers[i % len(markers)], linestyle="-" if len(xs) > 1 else "none",
                    linewidth=2.2 if main else 1.4, markersize=7 if ours else 5,
                    color="C3" if main else ("C1" if ours else _OTHER_COLOURS[i % len(_OTHER_COLOURS)]),
                    label=method, zorder=3 if ours else 2)
            plotted = True
            if ours:
                for x, y, n in zip(xs, ys, names):
                    ax.annotate(str(n), (x, y), textcoords="offset points", xytext=(5, 5),
                                fontsize=8, color="C3" if main else "C1")
        if plotted:
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.legend(loc="best", fontsize=9)
        else:
            ax.text(0.5, 0.5, "no positive data", ha="center", va="center",
                    transform=ax.transAxes)
        ax.set_xlabel("render time (s)")
        ax.set_ylabel(labels.get(metric, metric))
        ax.grid(True, which="both", alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(os.fspath(path), dpi=_PLOT_DPI)
    return os.fspath(path)


class ReportIncomplete(RuntimeError):
    """Some late step of a report failed; everything before it is on disk.
    `paths`: the files that were written; `failures`: one line per failed step."""

    def __init__(self, paths: Dict[str, str], failures: Sequence[str]):
        self.paths, self.failures = dict(paths), list(failures)
        super().__init__("; ".join(self.failures))


def write_report(directory, runs: Sequence[Run], meta: Mapping,
                 failures: Sequence[str] = ()) -> Dict[str, str]:
    """Write report.json and error_vs_time.csv (the numbers, first), then error_vs_time.png
    and report.md, into directory (created if needed). meta: free-form, e.g. {"scene": ...,
    "resolution": [w, h], "reference_spp": 4096, "reference_image": "ref.png"}.
    Returns {"json", "csv", "png", "md"} → path. A failure after the numbers are written
    raises ReportIncomplete naming it, with `failures` (earlier failed steps) included; the
    markdown is still written, without the plot if that is what failed."""
    runs = list(runs)
    for r in runs:
        if not isinstance(r, Run):
            raise TypeError(f"runs must be Run objects, got {type(r).__name__}")
    os.makedirs(directory, exist_ok=True)
    failures = list(failures)
    paths = {
        "json": os.path.join(directory, "report.json"),
        "csv": os.path.join(directory, "error_vs_time.csv"),
        "png": os.path.join(directory, "error_vs_time.png"),
        "md": os.path.join(directory, "report.md"),
    }
    from .presets import SWEEP
    noise = meta.get("reference_noise")
    sweep = sweep_check(runs, noise if isinstance(noise, Mapping) else None, order=SWEEP)
    def meta_now():
        return dict(meta, failed_steps=list(failures)) if failures else meta
    write_json(paths["json"], runs, meta_now(), sweep)
    failures_written = list(failures)
    write_csv(paths["csv"], runs)
    title = meta.get("scene") if isinstance(meta.get("scene"), str) else None
    plot = "error_vs_time.png"
    try:
        plot_error_vs_time(paths["png"], runs, title=f"Error vs time: {title}" if title else "Error vs time")
    except Exception as exc:  # noqa: BLE001 - matplotlib missing or broken: keep the numbers
        failures.append(f"plot ({type(exc).__name__}: {exc})")
        plot = None
        del paths["png"]
    write_markdown(paths["md"], runs, meta_now(), plot_name=plot, csv_name="error_vs_time.csv",
                   sweep=sweep)
    if failures != failures_written:         # the plot failed after the numbers were written
        write_json(paths["json"], runs, meta_now(), sweep)
    if failures:
        raise ReportIncomplete(paths, failures)
    return paths
