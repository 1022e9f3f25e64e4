#!/usr/bin/python3
"""Measures of a tradeoff run that report.json does not hold (docs/tradeoff.md).

    /usr/bin/python3 bench/tradeoff_measures.py DIR            # fronts, and the block's edge mask
    /usr/bin/python3 bench/tradeoff_measures.py DIR --rows VIEW [FRAME...]   # RMSE by rows
    /usr/bin/python3 bench/tradeoff_measures.py DIR --tables   # docs/tradeoff.md's frame tables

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
                    error = grid(v["name"], "error")
                    inside = whole & (grid(v["name"], "evaluations") > 0)
                    kept = error[inside & ~edges]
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


def main(argv):
    folder = argv[1]
    report, grid = load(folder)
    if len(argv) > 2 and argv[2] == "--tables":
        return tables(report, grid)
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
        kept = error[inside & ~edges]
        rmse = math.sqrt(float(np.mean(kept ** 2)))
        points.append((v["name"], cpu[v["name"]], rmse))
        print(f"{v['name']:38s} interior {math.sqrt(float(np.mean(error[inside] ** 2))):.3e}  "
              f"without edges {rmse:.3e}  median {np.median(kept):.2e}  "
              f"90th pct {np.percentile(kept, 90):.2e}")
    print(f"front, block interior without face edges: {show(front(points))}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
