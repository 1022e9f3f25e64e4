#!/usr/bin/python3
"""Measures of a tradeoff run that report.json does not hold (docs/tradeoff.md).

    /usr/bin/python3 bench/tradeoff_measures.py DIR            # fronts, and the block's edge mask
    /usr/bin/python3 bench/tradeoff_measures.py DIR --rows VIEW [FRAME...]   # RMSE by rows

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


def main(argv):
    folder = argv[1]
    report, grid = load(folder)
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
    whole = grid("block-supersample-32", "evaluations") >= 1024
    edges = grid("faces-point", "error") > 1e-5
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
        print(f"{v['name']:32s} interior {math.sqrt(float(np.mean(error[inside] ** 2))):.3e}  "
              f"without edges {rmse:.3e}  median {np.median(kept):.2e}  "
              f"90th pct {np.percentile(kept, 90):.2e}")
    print(f"front, block interior without face edges: {show(front(points))}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
