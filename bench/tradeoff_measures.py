#!/usr/bin/python3
"""Measures of a tradeoff run that report.json does not hold (docs/tradeoff.md).

    /usr/bin/python3 bench/tradeoff_measures.py DIR            # fronts, and the block's edge mask
    /usr/bin/python3 bench/tradeoff_measures.py DIR --rows VIEW [FRAME...]   # RMSE by rows
    /usr/bin/python3 bench/tradeoff_measures.py DIR --tables   # docs/tradeoff.md's frame tables
    /usr/bin/python3 bench/tradeoff_measures.py --targets DIR [DIR...]   # issue 14's targets
    /usr/bin/python3 bench/tradeoff_measures.py DIR --tolerances   # what an octave tolerance gives

`--targets` judges issue 14's targets from one run or several of the same job: each frame's CPU is
the median over the runs (the CPU column's noise decides ties in one run), its errors the first
run's, and every other run must give the same errors to 1e-12, or the script says which differ.

From DIR/report.json and DIR/maps (each frame's largest channel error a pixel, and its
evaluations). The block's interior without its face edges leaves out the pixels where the grey
copy of the block ("faces-point" against "faces-supersample-32") differs by more than 1e-5: the
pixels whose reference samples see more than one shade. Its RMSE is over each pixel's largest
channel error (the maps'), not over the three channels as report.json's; medians and 90th
percentiles too. The Pareto fronts are chart_tradeoff's (master/charts.py `pareto`): frames by
CPU, each kept that lowers the error.
"""
import json
import math
import os
import sys

import numpy as np


def load(folder):
    report = json.load(open(os.path.join(folder, "report.json")))
    width, height = report["maps"]["width"], report["maps"]["height"]

    def grid(name, kind):
        path = os.path.join(folder, "maps", f"{name}.{kind}.f32")
        return np.fromfile(path, "<f4").reshape(height, width)

    return report, grid


def front(points):
    best, out = math.inf, []
    for p in sorted(points, key=lambda p: (p[1], p[2])):
        if p[2] < best:
            out.append(p)
            best = p[2]
    return out


def show(points):
    return ", ".join(f"{name} ({cpu:.3f} s, {error:.4g})" for name, cpu, error in points)


KERNELS = {"surface": "K_surf", "ray": "K_ray", "pixel": "pixel"}


def short(x):
    """2e-2, 5e-4, 1e6: a tolerance or a spread as the frame names write it."""
    mantissa, exponent = f"{x:.0e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def kernel_text(v):
    """The frame tables' kernel column: the kernel and what else sets the frame apart."""
    mode, kernel = v["mode"], KERNELS.get(v.get("kernel"), v.get("kernel"))
    if mode == "point":
        text = "pixel" if kernel == "pixel" else ""  # point ignores its kernel
    elif mode == "supersample":
        text = ""
    elif mode == "clamp":
        text = "K_surf (its width)"
    elif mode == "adaptive":
        # Reports before the rule was written down name it in the frame's name only.
        rule = v.get("rule") or ("genz-malik" if "-gm-" in v["name"] else "paper")
        text = f"{kernel}, {rule}"
    elif mode == "octave" and v["spread"] >= 1e5:
        text = f"{kernel} x {short(v['spread'])} (every octave replaced)"
    elif mode == "octave":
        text = f"{kernel}, order {v['order']}, tolerance {short(v['tolerance'])}"
    elif mode == "gauss" and v.get("rule") == "radon":
        text = f"{kernel}, Radon's 7 points"
    else:
        text = kernel
    if v.get("edges", 0) > 0:
        text += f"{', ' if text else ''}edges {v['edges']} x {v['edges']}"
    return text


def edge_mask(grid):
    """The block's interior (its reference's samples all textured) and its face-edge pixels."""
    whole = grid("block-supersample-32", "evaluations") >= 1024
    edges = grid("faces-point", "error") > 1e-5
    return whole, edges


def tables(report, grid):
    """docs/tradeoff.md's two frame tables, rebuilt from one run."""
    by_name = {v["name"]: v for v in report["variants"]}
    has_faces = "faces-point" in by_name and "block-supersample-32" in by_name
    for view, title in (("plane-supersample-32", "plane"), ("block-supersample-32", "block")):
        if view not in by_name:
            continue
        prefix = title + "-"
        rows = [v for v in report["variants"] if v.get("compared_with") == view] + [by_name[view]]
        block = title == "block" and has_faces
        head = ["frame", "kernel", "CPU s", "evaluations a pixel", "RMSE", "far RMSE",
                "interior RMSE"]
        head += ["without face edges", "its median", "its 90th pct", "unresolved", "edges"] \
            if block else ["unresolved", "bounded", "edges", "far mean"]
        print("| " + " | ".join(head) + " |")
        print("|" + "---|" * len(head))
        if block:
            whole, edges = edge_mask(grid)
        for v in rows:
            reference = v["name"] == view
            name = v["name"][len(prefix):] if v["name"].startswith(prefix) else v["name"]
            acc = v.get("accuracy") or {}
            rmse = [f"{acc[p]['rmse']:.4g}" if acc and acc[p].get("rmse") is not None else ""
                    for p in ("whole", "far", "interior")]
            cells = [name + (" (reference)" if reference else ""), kernel_text(v),
                     f"{v['timing']['cpu_seconds']:.3f}",
                     f"{v['evaluations']['mean_textured']:.1f}"] + rmse
            flags = v["flags"]
            if block:
                if reference:
                    cells += ["", "", ""]
                else:
                    kept = edge_free_errors(grid, v["name"], whole, edges)
                    cells += [f"{math.sqrt(float(np.mean(kept ** 2))):.3g}",
                              f"{np.median(kept):.3g}", f"{np.percentile(kept, 90):.3g}"]
                cells += [str(flags["unresolved"]), str(flags.get("edges", 0))]
            else:
                far = v.get("far_mean") or [math.nan]
                cells += [str(flags["unresolved"]), str(flags["bounded"]),
                          str(flags.get("edges", 0)), f"{far[0]:.4f}"]
            print("| " + " | ".join(cells) + " |")
        print()
    return 0


def edge_free_errors(grid, name, whole, edges):
    """A block frame's errors (largest channel) over its interior without the face-edge pixels."""
    return grid(name, "error")[whole & (grid(name, "evaluations") > 0) & ~edges]


def edge_free_rmse(grid, name, whole, edges):
    """A block frame's RMSE over its interior without the face-edge pixels (largest channel)."""
    return math.sqrt(float(np.mean(edge_free_errors(grid, name, whole, edges) ** 2)))


def targets(folders):
    """Issue 14's targets, on per-frame median CPU over the runs in `folders`."""
    runs = [load(f) for f in folders]
    report, grid = runs[0]
    frames = {v["name"]: v for v in report["variants"]}
    whole, edges = edge_mask(grid)
    errors = {}
    for name, v in frames.items():
        acc = v.get("accuracy")
        if not acc:
            continue
        e = {part: acc[part]["rmse"] for part in ("whole", "far", "interior")}
        if v.get("compared_with") == "block-supersample-32" or name == "block-supersample-32":
            e["edge-free"] = edge_free_rmse(grid, name, whole, edges)
        errors[name] = e
    cpu = {name: [] for name in frames}
    for folder, (other, other_grid) in zip(folders, runs):
        for v in other["variants"]:
            if v["name"] not in frames:
                continue
            cpu[v["name"]].append(v["timing"]["cpu_seconds"])
            acc = v.get("accuracy")
            if acc and any(abs(acc[p]["rmse"] - errors[v["name"]][p]) > 1e-12
                           for p in ("whole", "far", "interior")):
                print(f"warning: {folder}: {v['name']} has other errors than {folders[0]}")
    median = {name: float(np.median(c)) for name, c in cpu.items() if c}
    print(f"{len(folders)} run(s): {', '.join(folders)}; CPU is each frame's median over them")

    def verdict(ok):
        return "met" if ok else "missed"

    print("\ntarget 1: a filtered frame at the supersample's error for at most 1/4 of its CPU")
    for scene, part, label in (("plane", "whole", "plane, whole"),
                               ("block", "interior", "block, report interior"),
                               ("block", "edge-free", "block, interior without face edges")):
        for samples in (4, 8):
            ref = f"{scene}-supersample-{samples}"
            if ref not in errors or part not in errors[ref]:
                continue
            bound = errors[ref][part]
            filtered = sorted((median[n], n) for n, e in errors.items()
                              if n.startswith(scene + "-") and "supersample" not in n
                              and part in e and e[part] <= bound)
            if not filtered:
                print(f"  {label}, {samples} x {samples}: no filtered frame reaches {bound:.4g}")
                continue
            c, n = filtered[0]
            share = c / median[ref]
            print(f"  {label}, {samples} x {samples}: {verdict(share <= 0.25)}: {n} "
                  f"{errors[n][part]:.4g} against {bound:.4g}, {c:.4f} s = {share:.3f} of "
                  f"{median[ref]:.4f} s")
            # The same without the `edges` frames (which supersample the pixels whose square
            # leaves the surface): one ray a pixel, its texture filtered.
            strict = [(c2, n2) for c2, n2 in filtered if not frames[n2].get("edges")]
            if strict and strict[0][1] != n:
                c2, n2 = strict[0]
                print(f"    one ray a pixel (no edges): {verdict(c2 / median[ref] <= 0.25)}: {n2} "
                      f"{errors[n2][part]:.4g}, {c2:.4f} s = {c2 / median[ref]:.3f}")
            elif strict:
                print("    one ray a pixel (no edges): the same frame")
            else:
                one_ray = [(e[part], m) for m, e in errors.items() if m.startswith(scene + "-")
                           and "supersample" not in m and not frames[m].get("edges")
                           and part in e]
                best = (f"the best, {min(one_ray)[1]}, errs {min(one_ray)[0]:.4g}" if one_ray
                        else "no such frame")
                print(f"    one ray a pixel (no edges): none reaches it ({best})")
    print("\ntarget 2: the interior fronts (no supersampled frame on them)")
    for view, part in (("plane-supersample-32", "interior"), ("block-supersample-32", "interior"),
                       ("block-supersample-32", "edge-free")):
        points = [(n, median[n], e[part]) for n, e in errors.items()
                  if frames[n].get("compared_with") == view and part in e]
        on = front(points)
        sampled = [p[0] for p in on if "supersample" in p[0]]
        print(f"  {view} {part}: {verdict(not sampled)}" +
              (f" ({', '.join(sampled)} on it)" if sampled else "") + f": {show(on)}")
        strict = front([p for p in points if not frames[p[0]].get("edges")])
        sampled = [p[0] for p in strict if "supersample" in p[0]]
        print(f"    without the edges frames: {'no supersampled frame on it' if not sampled else ', '.join(sampled) + ' on it'}")
        # The same front on the other axis, evaluations a textured pixel (a supersample's is a ray
        # and a point sample; an octave frame's a node of its kept octaves).
        by_count = front([(n, frames[n]["evaluations"]["mean_textured"], e)
                          for n, _, e in points])
        sampled = [p[0] for p in by_count if "supersample" in p[0]]
        print(f"    by evaluations a pixel: {'no supersampled frame on it' if not sampled else ', '.join(sampled) + ' on it'}")
    if "plane-gauss-3" in errors and "plane-point" in median:
        print("\nthe octave mode")
        octave = [n for n in errors if n.startswith("plane-") and frames[n]["mode"] == "octave"]
        # Each frame's far mean against the true mean of what its kernel averages (report.json's
        # energy.frames: the plane's, or K_surf's slab), the target's 1 %, channel by channel.
        truth = report.get("energy", {}).get("frames", {})
        far = [frames[n]["far_mean"][0] for n in octave if frames[n].get("far_mean")]
        off = [abs(f / t - 1.0) for n in octave if frames[n].get("far_mean") and n in truth
               for f, t in zip(frames[n]["far_mean"], truth[n]["mean"])]
        if far and off:
            print(f"  far means of {len(far)} octave frames: {min(far):.4f} to {max(far):.4f}, "
                  f"each within {100 * max(off):.2f} % of its true mean (energy.frames): "
                  f"{verdict(max(off) <= 0.01)}")
        else:
            print("  no octave frame with a far mean and a true mean: missed")
        # Point sampling's CPU: the cheaper of the plane's two point frames (the same pixels, bit
        # for bit). plane-point is the job's first frame, dispatched while the workers warm up
        # (page faults, Embree's and TBB's first use), and costs about 1.3 ms more for it.
        points = [median[n] for n in ("plane-point", "plane-pixel-point") if n in median]
        point = float(np.min(points))
        gauss = errors["plane-gauss-3"]["whole"]
        useful = sorted((median[n], n) for n in octave if errors[n]["whole"] <= gauss
                        and frames[n]["spread"] < 1e5)
        if not useful:
            print(f"  no octave frame within Gauss-3's error ({gauss:.4g})")
            return 0
        c, n = useful[0]
        each = ", ".join(f"{m} {median[m]:.4f} s: {c / median[m]:.2f} x"
                         for m in ("plane-point", "plane-pixel-point") if m in median)
        print(f"  against each point frame: {each}")
        print(f"  the cheapest octave frame within Gauss-3's error ({gauss:.4g}): {n}, {c:.4f} s, "
              f"{c / point:.2f} x point ({point:.4f} s, the cheaper of {len(points)} point frames: "
              f"{verdict(c <= 2 * point)}), {c / median['plane-gauss-3']:.2f} of Gauss-3 "
              f"({median['plane-gauss-3']:.4f} s: {verdict(c <= median['plane-gauss-3'] / 5)})")
    return 0


def tolerances(report, grid):
    """The octave mode's `tolerance` is a threshold on a modelled per-octave error, not a bound on
    a pixel's (docs/octave.md, "Which octaves"). What it gives: for each octave frame over the pixel
    kernel (whose reference, the 32 x 32 supersample, converges to the same integral), the share of
    its textured pixels whose largest channel error is within the tolerance and within twice it,
    and their RMSE. The reference's own error (supersample 16 x 16 against it: 0.0029 on the plane)
    sets a floor under what the small tolerances can show. Left out: frames whose spread replaces
    every octave (the floor: its tolerance means nothing). Counted in: an `edges` frame's
    supersampled pixels, and the block's pixels across its face edges, which no tolerance reaches
    (the block's figures are theirs more than the filter's)."""
    print("frame                                 tolerance  pixels  within  within 2x  RMSE")
    for v in report["variants"]:
        if v.get("mode") != "octave" or v.get("kernel") != "pixel" or not v.get("accuracy"):
            continue
        if v.get("spread", 1.0) >= 1e5:
            continue
        e = grid(v["name"], "error")
        inside = grid(v["name"], "evaluations") > 0
        t = v["tolerance"]
        within = float(np.mean(e[inside] <= t))
        within2 = float(np.mean(e[inside] <= 2 * t))
        rmse = math.sqrt(float(np.mean(e[inside] ** 2)))
        print(f"{v['name']:36s}  {t:9.3g}  {int(inside.sum()):6d}  {within:6.1%}  {within2:9.1%}"
              f"  {rmse:.4f}")
    return 0


def main(argv):
    if len(argv) < 2 or argv[1] in ("-h", "--help"):
        print(__doc__.strip())
        return 0 if len(argv) >= 2 else 2
    folders = argv[2:] if argv[1] == "--targets" else argv[1:2]
    if not folders:
        print("tradeoff_measures: --targets needs at least one run's folder", file=sys.stderr)
        return 2
    for folder in folders:
        if not os.path.isfile(os.path.join(folder, "report.json")):
            print(f"tradeoff_measures: {folder}: no report.json (a folder of `solidfarm-master run "
                  "jobs/tradeoff.toml --out DIR`)", file=sys.stderr)
            return 2
    if argv[1] == "--targets":
        return targets(folders)
    folder = folders[0]
    report, grid = load(folder)
    if len(argv) > 2 and argv[2] == "--tables":
        return tables(report, grid)
    if len(argv) > 2 and argv[2] == "--tolerances":
        return tolerances(report, grid)
    frames = [v for v in report["variants"] if v.get("accuracy")]
    cpu = {v["name"]: v["timing"]["cpu_seconds"] for v in report["variants"]}
    if len(argv) > 3 and argv[2] == "--rows":
        view = argv[3]
        group = [v["name"] for v in frames if v["compared_with"] == view]
        if len(argv) > 4:
            group = [n for n in group if n in argv[4:]]
        band = 20
        print("rows     " + " ".join(f"{n[-12:]:>12}" for n in group))  # each name's last 12
        maps = {n: (grid(n, "error"), grid(n, "evaluations")) for n in group}
        height = next(iter(maps.values()))[0].shape[0]
        for y0 in range(0, height, band):
            cells = []
            for n in group:
                e, ev = maps[n][0][y0:y0 + band], maps[n][1][y0:y0 + band]
                inside = ev > 0
                cells.append(math.sqrt(float(np.mean(e[inside] ** 2))) if inside.any() else math.nan)
            if not all(math.isnan(c) for c in cells):
                print(f"{y0:3d}-{y0 + band - 1:3d}  " + " ".join(f"{c:12.5f}" for c in cells))
        return 0
    for view in sorted({v["compared_with"] for v in frames}):
        group = [v for v in frames if v["compared_with"] == view]
        for part in ("whole", "interior"):
            points = [(v["name"], cpu[v["name"]], v["accuracy"][part]["rmse"]) for v in group]
            print(f"front, {view}, {part}: {show(front(points))}")
    if "faces-point" not in cpu or "block-supersample-32" not in cpu:
        return 0
    whole, edges = edge_mask(grid)
    print(f"block interior: {int(whole.sum())} pixels, {int((whole & edges).sum())} of them across "
          "a shading edge")
    points = []
    for v in frames:
        if v["compared_with"] != "block-supersample-32":
            continue
        error = grid(v["name"], "error")
        inside = whole & (grid(v["name"], "evaluations") > 0)
        kept = edge_free_errors(grid, v["name"], whole, edges)
        rmse = edge_free_rmse(grid, v["name"], whole, edges)
        points.append((v["name"], cpu[v["name"]], rmse))
        print(f"{v['name']:38s} interior {math.sqrt(float(np.mean(error[inside] ** 2))):.3e}  "
              f"without edges {rmse:.3e}  median {np.median(kept):.2e}  "
              f"90th pct {np.percentile(kept, 90):.2e}")
    print(f"front, block interior without face edges: {show(front(points))}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
