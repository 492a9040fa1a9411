"""What the bench writes: each scene's summary, the scaling plot and bench.md."""
from __future__ import annotations

import os

from . import common
from .common import speedup_entry
from .viewport import VIEWPORT_ORBIT_DEG, VIEWPORT_TARGET_STEP

def md_table(header, rows):
    """core/report.py's table writer (imported late: the add-on is loaded by then)."""
    from glossy_planes.core.report import md_table as write
    return write(header, rows)


class BenchReport:
    """The parent's writing: per-scene summaries, the scaling plot, bench.md."""

    def summarise_scene(self, name, runs, raws, meta):
        by = {}
        for r in runs:
            by.setdefault(r.method, []).append(r)
        ours = [r for r in runs if r.method == "glossy_planes"]
        speed = {}
        for r in ours:
            speed[r.setting] = {}
            for other in ("mitsuba", "cycles"):
                if other in by:
                    speed[r.setting][other] = {m: speedup_entry(r, by[other], m)
                                               for m in ("flip", "relmse")}
        get = lambda m, s: next((r for r in runs if r.method == m and r.setting == s), None)
        fused, multi = get("glossy_planes", "default"), get("glossy_planes_multipass", "multipass")
        ratio = None
        if fused and multi:
            ratio = {"fused_seconds": fused.seconds, "multipass_seconds": multi.seconds,
                     "multipass_over_fused": multi.seconds / fused.seconds,
                     "fused_flip": fused.flip, "multipass_flip": multi.flip}
        passes = None
        if fused:
            rp = raws[id(fused)]["passes"]
            slowest = max(rp, key=rp.get) if rp else None
            passes = {"passes_seconds": rp, "slowest": slowest,
                      "slowest_share": rp[slowest] / max(sum(rp.values()), 1e-12) if slowest else None,
                      "note": "stats['passes'] of the median timed run",
                      "cached_rerun": raws[id(fused)].get("cached_rerun")}
        table = []
        for r in runs:
            raw = raws[id(r)]
            row = {"method": r.method, "setting": r.setting, "seconds": r.seconds,
                   "repeats": len(raw["times"]), "times": raw["times"],
                   "warmup_seconds": raw.get("warmup_seconds"), "flip": r.flip,
                   "relmse": r.relmse, "rmse": r.rmse, "psnr": r.psnr, "ssim": r.ssim,
                   "flip_reflector": r.extra.get("flip_reflector"),
                   "relmse_reflector": r.extra.get("relmse_reflector"),
                   "peak_rss_mb": raw["peak_rss_mb"], "rss_mb": raw["rss_mb"], "load1": raw["load1"],
                   "image": os.path.join(name, r.extra["image"])}
            if r.method.startswith("glossy_planes"):
                row.update({k: raw.get(k) for k in ("planes", "planes_per_target", "rays",
                                                     "rays_capped", "planes_capped", "texture_layers",
                                                     "skipped_targets", "passes", "supersample",
                                                     "sample_textures_reused", "cached_rerun",
                                                     "reads_per_pixel")})
            table.append(row)
        from glossy_planes.core.presets import SWEEP
        from glossy_planes.core.report import sweep_check
        sweep = sweep_check(runs, meta.get("reference_noise"), order=SWEEP)
        return {"runs": table, "equal_error_speedup": speed, "fused_vs_multipass": ratio,
                "default_passes": passes, "meta": meta, "sweep": sweep,
                "report": os.path.join(name, "report.md")}

    # ------------------------------------------------------------------ scaling

    def plot_scaling(self, scaling, path):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        import numpy as np
        series = [s for s in ("resolution", "triangles", "planes", "rays") if s in scaling]
        if not series:
            return None
        fig = Figure(figsize=(4.2 * len(series), 4.0), dpi=100)
        FigureCanvasAgg(fig)
        axes = fig.subplots(1, len(series), squeeze=False)[0]
        for ax, s in zip(axes, series):
            d = scaling[s]
            xs = np.array([p["x"] for p in d["points"]], float)
            ys = np.array([p["seconds"] for p in d["points"]], float)
            ax.loglog(xs, ys, "o-", color="C3", label="measured")
            k = d["exponent"]
            if k is not None and len(xs) > 1:
                c = np.polyfit(np.log(xs), np.log(ys), 1)
                xx = np.geomspace(xs.min(), xs.max(), 20)
                ax.loglog(xx, np.exp(np.polyval(c, np.log(xx))), "--", color="0.4",
                          label=f"fit: t ~ x^{k:.2f}")
            ax.set_xlabel(d["x_label"])
            ax.set_ylabel("seconds (default preset)")
            ax.set_title(f"vs {s}")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=8)
        fig.suptitle("Glossy Planes default preset, demo scene: time scaling")
        fig.tight_layout()
        fig.savefig(path)
        return path

    # ------------------------------------------------------------------ the large size

    def large_size_markdown(self, doc):
        """The large-size section: per scene, our default preset's and Mitsuba's times at the
        main and the large size, the exponent of time against pixels between them, FLIP, and
        the equal-error speed-ups at each size."""
        from .common import fit_exponent, image_size, size_label
        large = self.cfg["large"]
        small_px = image_size(self.cfg["res"])
        large_px = image_size(large["res"])
        px = [small_px[0] * small_px[1], large_px[0] * large_px[1]]
        common_spp = [n for n in large["mitsuba_spp"] if n in self.cfg["mitsuba_spp"]]
        spp = max([n for n in common_spp if n <= 16] or common_spp or [None])
        L = [f"## {size_label(self.cfg['res'])} and {size_label(large['res'])}: time against pixels", "",
             f"Scenes {', '.join(large['scenes'])} again at {size_label(large['res'])}, "
             f"against Mitsuba alone: a {large['reference_spp']}-spp reference, Mitsuba at "
             f"{', '.join(str(n) for n in large['mitsuba_spp'])} spp, our default preset; same "
             "timing as above. Exponent = slope of log(seconds) against log(pixels) between the "
             f"two sizes ({px[1] / px[0]:.2f} times the pixels); Mitsuba's at {spp} spp. "
             "Equal-error speed-ups as above, each size against its own reference.", ""]
        get = lambda summary, method, setting: next(
            (r for r in summary["runs"] if r["method"] == method and r["setting"] == setting), None)
        e = lambda k: "" if k is None else f"{k:.2f}"
        rows = []
        for name, big in doc["large"].items():
            small = doc["scenes"].get(name)
            if small is None:
                continue
            ours = [get(x, "glossy_planes", "default") for x in (small, big)]
            mits = [get(x, "mitsuba", f"spp={spp}") for x in (small, big)]
            if None in ours:
                continue
            sp = [x["equal_error_speedup"].get("default", {}).get("mitsuba", {}) for x in (small, big)]
            rows.append([name, f"{ours[0]['seconds']:.3f}", f"{ours[1]['seconds']:.3f}",
                         e(fit_exponent(px, [r["seconds"] for r in ours])),
                         e(fit_exponent(px, [r["seconds"] for r in mits])) if None not in mits else "",
                         f"{ours[0]['flip']:.4f}", f"{ours[1]['flip']:.4f}",
                         sp[0].get("flip", {}).get("text", ""), sp[1].get("flip", {}).get("text", ""),
                         sp[1].get("relmse", {}).get("text", ""),
                         f"[report]({big['report']})"])
        L += md_table(["scene", f"ours {size_label(self.cfg['res'])} s", f"ours {size_label(large['res'])} s",
                       "exponent (ours)", "exponent (Mitsuba)", f"FLIP {size_label(self.cfg['res'])}",
                       f"FLIP {size_label(large['res'])}", f"equal-FLIP {size_label(self.cfg['res'])}",
                       f"equal-FLIP {size_label(large['res'])}", f"equal-relMSE {size_label(large['res'])}",
                       "report"], rows)
        return L + [""]

    # ------------------------------------------------------------------ output

    def markdown(self, doc):
        L = ["# Glossy Planes benchmark", ""]
        m = doc["meta"]
        L += [f"- command: `{m['command']}`",
              f"- total time: {m['total_seconds']:.1f} s ({m['total_seconds'] / 60:.1f} min)",
              f"- machine: {m['machine']}; GPU module: {m.get('gpu')}",
              f"- Blender {m.get('blender')}, mitsuba variant {m.get('mitsuba_variant')}",
              f"- timing: {m['timing']}",
              f"- peak memory: {m['peak_memory']}",
              f"- Cycles: {m['cycles']}",
              f"- EEVEE: {m['eevee']}",
              "- Cycles converges to its own material model (GGX with Fresnel), not to the Phong "
              "lobe of the Mitsuba reference, so its error flattens with more samples; a '>' "
              "bound against Cycles says only that Cycles did not reach our error within its "
              "largest sample count.",
              f"- load average (1 min) at start / end: {m['load_start']} / {m['load_end']} "
              f"(another process may have used the CPU; each run's `load1` is in bench.json)",
              ""]
        for name, s in doc["scenes"].items():
            sm = s["meta"]
            L += [f"## Scene `{name}` ({sm['resolution'][0]}x{sm['resolution'][1]})", "",
                  f"Reference: Mitsuba {sm['mitsuba_variant']} {sm['reference_spp']} spp ("
                  + ("read from OUT/cache" if sm["reference_cached"]
                     else f"rendered in {sm['reference_seconds']:.1f} s") + ")"
                  + (f", its own noise vs another seed: FLIP {sm['reference_noise']['flip']:.4f}, "
                     f"relMSE {sm['reference_noise']['relmse']:.5f}" if sm.get("reference_noise") else "")
                  + f". Report: [{s['report']}]({s['report']}), "
                  f"![error vs time]({name}/error_vs_time.png)", ""]
            rows = []
            for r in s["runs"]:
                rd = r.get("reads_per_pixel") or {}
                rows.append([r["method"], r["setting"], f"{r['seconds']:.3f}", str(r["repeats"]),
                             f"{r['flip']:.4f}", f"{r['relmse']:.5f}",
                             "" if r["flip_reflector"] is None else "%.4f" % r["flip_reflector"],
                             f"{r['peak_rss_mb']:.0f}", str(r.get("planes", "")),
                             str(sum(r["rays"].values())) if isinstance(r.get("rays"), dict) else "",
                             "%.0f" % rd["mean"] if rd else "", "%.0f" % rd["p99"] if rd else ""])
            L += md_table(["method", "setting", "seconds", "repeats", "FLIP", "relMSE", "FLIP reflector",
                           "peak RSS MB", "planes", "rays", "slab reads/px mean", "p99"], rows)
            L += ["", "Equal-error speed-up of our presets (report.equal_error_speedup: the time "
                  "the other method needs to reach our error, log-log interpolated on its "
                  "measured curve, over our time; > 1 means we are faster, < 1 that it is). "
                  "Where our error is off its measured curve, a bound: '>' it never reaches our "
                  "error (bound = its slowest run / our time), '<' it beats our error at its "
                  "fastest run:", ""]
            f = lambda v: "" if v is None else v["text"]
            L += md_table(["preset", "vs Mitsuba (FLIP)", "vs Mitsuba (relMSE)", "vs Cycles (FLIP)",
                           "vs Cycles (relMSE)"],
                          [[p, f(d.get("mitsuba", {}).get("flip")), f(d.get("mitsuba", {}).get("relmse")),
                            f(d.get("cycles", {}).get("flip")), f(d.get("cycles", {}).get("relmse"))]
                           for p, d in s["equal_error_speedup"].items()])
            sw = s.get("sweep") or {}
            if len(sw.get("settings", [])) > 1:
                L += [""] + ([f"- **Preset sweep warning:** {w}" for w in sw["flags"]] or
                             [f"Preset sweep {' → '.join(sw['settings'])}: FLIP and relMSE fall at "
                              f"every step."])
            fm = s["fused_vs_multipass"]
            if fm:
                L += ["", f"Fused vs multi-pass (default quality): fused {fm['fused_seconds']:.3f} s, "
                      f"multi-pass {fm['multipass_seconds']:.3f} s, multi-pass / fused = "
                      f"{fm['multipass_over_fused']:.2f}"]
            dp = s["default_passes"]
            if dp:
                L += ["", "Per-pass seconds of the default preset (median run): "
                      + ", ".join(f"{k} {v:.4f}" for k, v in dp["passes_seconds"].items())
                      + f". Slowest: **{dp['slowest']}** ({dp['slowest_share'] * 100:.0f} %)."]
                cr = dp.get("cached_rerun")
                if cr:
                    L += ["", f"All our timings above are from scratch (sample-texture cache freed "
                          f"before each run). The default preset re-rendered with nothing changed, "
                          f"reusing the previous render's sample textures "
                          f"({'reused' if cr['reused'] else 'NOT reused'}): {cr['seconds']:.3f} s "
                          f"(median of {len(cr['times'])})."]
            L.append("")
        if doc.get("large"):
            L += self.large_size_markdown(doc)
        if doc["scaling"]:
            n = self.cfg["scaling_repeats"]
            L += ["## Scaling of the default preset (demo scene)", "",
                  f"Each series: one untimed warm-up at its first point, then per point the median "
                  f"of {n} timed runs (1 where a run takes over {common.SLOW:g} s). Sample textures are "
                  f"rebuilt for every run. Exponent = least-squares slope of log(seconds) against "
                  f"log(x), fitted to the medians and, less sensitive to other load on the CPU, "
                  f"to the fastest run of each point. Resolution: {self.cfg['scaling_res']}² "
                  f"except in the resolution series. Planes: d_pix 0.01 px, max_planes = point "
                  f"(per target, two targets). Rays: max_rays = point.", ""]
            e = lambda k: "" if k is None else f"{k:.2f}"
            L += md_table(["series", "x", "exponent (medians)", "exponent (fastest runs)"],
                          [[sname, d["x_label"], e(d["exponent"]), e(d.get("exponent_of_min_times"))]
                           for sname, d in doc["scaling"].items()])
            rows = []
            for sname, d in doc["scaling"].items():
                for p in d["points"]:
                    ps = p.get("passes") or {}
                    sl = max(ps, key=ps.get) if ps else ""
                    rows.append([sname, str(p["point"]), str(p["x"]), f"{p['seconds']:.3f}",
                                 f"{min(p['times']):.3f}", str(len(p["times"])), str(p["planes"]),
                                 str(sum(p["rays"].values())), str(p["target_triangles"]),
                                 f"{sl} {ps.get(sl, 0):.3f} s"])
            L += [""] + md_table(["series", "setting", "x", "seconds (median)", "fastest", "repeats",
                                  "planes", "rays", "target triangles", "slowest pass"], rows)
            L += ["", "![scaling](scaling.png)", ""]
        if doc.get("viewport"):
            from glossy_planes.core.viewport import DRAFT_PIXEL_SIZE
            L += ["## Viewport frames", "",
                  f"`operators/viewport.py` at {common.size_label(self.cfg['res'])}, warm: a full frame from scratch, "
                  f"a frame after the view orbits {VIEWPORT_ORBIT_DEG:g}° about the targets' centre "
                  f"(sample textures kept), a frame after one target moves "
                  f"{VIEWPORT_TARGET_STEP:g} m (scene re-read, its own textures redrawn). "
                  f"A draft renders one pixel per {DRAFT_PIXEL_SIZE}×{DRAFT_PIXEL_SIZE} of the view; "
                  "draft / final is its time over the final frame's in the same case.", ""]
            rows = []
            for sname, runs in doc["viewport"].items():
                final = {r["case"]: r["seconds"] for r in runs if r["quality"] == "final"}
                for r in runs:
                    ps = {k: v for k, v in (r.get("passes") or {}).items() if k != "read_scene"}
                    sl = max(ps, key=ps.get) if ps else ""
                    drawn = ", ".join(r["textures_drawn"]) or ("none (reused)" if r["textures_reused"]
                                                               else "none (copied)")
                    ratio = (f"{r['seconds'] / final[r['case']]:.2f}"
                             if r["quality"] == "draft" and final.get(r["case"]) else "")
                    rows.append([sname, r["quality"], r["case"], f"{r['seconds']:.3f}",
                                 f"{min(r['times']):.3f}", ratio, drawn, f"{sl} {ps.get(sl, 0):.3f} s"])
            L += md_table(["scene", "quality", "case", "seconds (median)", "fastest", "draft / final",
                           "textures drawn", "slowest pass"], rows)
            L.append("")
        if doc.get("warnings"):
            L += ["## Warnings", ""]
            for w in doc["warnings"]:
                L.append(f"- {w['worker']}: {w['why']}")
            L.append("")
        if doc["failures"]:
            L += ["## Failures", ""]
            for fl in doc["failures"]:
                L.append(f"- {fl['worker']}: {fl['why']}")
                for line in fl["output_tail"][-5:]:
                    L.append(f"    - `{line}`")
            L.append("")
        return "\n".join(L) + "\n"
