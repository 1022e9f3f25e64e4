#!/usr/bin/python3
"""The report's charts, drawn with matplotlib from report.json and its raw maps (docs/report.md).

    charts.py run DIR        DIR/report.json, DIR/maps/*.f32 -> DIR/chart_*.{png,svg}, maps,
                             DIR/<variant>.png -> DIR/contact_sheet_labelled.{png,svg}
    charts.py compare OUT    OUT/comparison.json -> OUT/comparison_*.{png,svg}

Run by /usr/bin/python3, which has Debian's python3-matplotlib and python3-numpy.
"""
import json
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")  # no display on a farm's master
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LogNorm  # noqa: E402

MODE_COLOURS = {
    "point": "#d62728",
    "clamp": "#ff7f0e",
    "gauss": "#1f77b4",
    "adaptive": "#2ca02c",
    "supersample": "#9467bd",
    "octave": "#8c564b",
}
# SVG keeps text as text, so a reader can search a chart and it scales for print.
plt.rcParams["svg.fonttype"] = "none"
plt.rcParams["font.size"] = 8


# A chart with a row per frame shows at most this many frames (a 45-inch page at 0.22 inch a
# row); more go on further pages,
# NAME_2.png, NAME_3.png, ...: matplotlib refuses an image past 2^16 pixels a side, and a label
# a row is only readable at this density anyway.
FRAMES_A_PAGE = 200
# The same for the grids of per-pixel maps.
MAPS_A_PAGE = 36


def pages(items, per_page):
    """(page name suffix, slice of items) for each page: "" for the first, "_2", "_3", ..."""
    chunks = [items[i:i + per_page] for i in range(0, len(items), per_page)] or [[]]
    return [("" if k == 0 else f"_{k + 1}", chunk) for k, chunk in enumerate(chunks)]


def save_whole(fig, path, **options):
    """Written under a temporary name and renamed, as the master writes every file of the report:
    a full disk or a kill leaves the old chart or none, never a truncated one."""
    partial = path + ".partial"
    try:
        fig.savefig(partial, format=os.path.splitext(path)[1][1:], **options)
        os.replace(partial, path)
    except BaseException:
        if os.path.exists(partial):
            os.remove(partial)
        raise


# zlib level 3 for the PNGs, not Pillow's 6: a third of the time for files about 3 % larger (the
# study's labelled contact sheet: 0.24 s against 0.66 s, 2.77 MB against 2.70).
PNG_OPTIONS = {"compress_level": 3}


def save(fig, folder, name, svg=True, dpi=110):
    try:
        save_whole(fig, os.path.join(folder, name + ".png"), dpi=dpi, pil_kwargs=PNG_OPTIONS)
        if svg:
            save_whole(fig, os.path.join(folder, name + ".svg"))
    finally:
        plt.close(fig)


def number(x):
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else math.nan


def job_name(report):
    # A report.json from elsewhere may lack any member but the frames' names (docs/report.md).
    job = report.get("job")
    return job.get("name", "?") if isinstance(job, dict) else "?"


def cpu_seconds(v):
    timing = v.get("timing") or {}
    cpu = number(timing.get("cpu_seconds"))
    return cpu if math.isfinite(cpu) else number(v.get("render_seconds"))


def evals_per_pixel(v):
    e = v.get("evaluations") or {}
    m = number(e.get("mean_textured"))
    return m if math.isfinite(m) else number(e.get("mean"))


def rmse(v, part="whole"):
    a = v.get("accuracy")
    return number(a[part]["rmse"]) if a else math.nan


def colour(v):
    return MODE_COLOURS.get(v.get("mode"), "#7f7f7f")


def pareto(points):
    """Indices of the points no other point beats in both cost and error (lower is better)."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], math.inf
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def chart_time(report, folder):
    for suffix, frames in pages(report["variants"], FRAMES_A_PAGE):
        chart_time_page(report, folder, frames, "chart_time" + suffix)


def chart_time_page(report, folder, frames, chart):
    names = [v["name"] for v in frames]
    y = np.arange(len(frames))
    fig, (left, right) = plt.subplots(
        1, 2, figsize=(10, 1.2 + 0.22 * len(frames)), sharey=True
    )
    left.barh(y, [cpu_seconds(v) for v in frames], color=[colour(v) for v in frames])
    left.plot([number(v.get("wall_seconds")) for v in frames], y, "k|", markersize=8,
              label="frame wall time")
    left.set_xlabel("CPU seconds summed over workers (bars), wall seconds (|)")
    left.set_xscale("log")
    left.legend(loc="lower right")
    right.barh(y, [evals_per_pixel(v) for v in frames], color=[colour(v) for v in frames])
    right.set_xscale("log")
    right.set_xlabel("texture evaluations per textured pixel")
    left.set_yticks(y, names)
    left.invert_yaxis()
    for mode, c in MODE_COLOURS.items():
        right.bar(0, 0, color=c, label=mode)
    right.legend(loc="lower right")
    fig.suptitle(f"{job_name(report)}: cost per frame")
    fig.tight_layout()
    save(fig, folder, chart)


# A frame's kernel is its marker (filled for the paper's kernels, hollow for the pixel kernel), its
# mode its colour, its view the front's line style: the trade-off chart tells kernels apart.
KERNEL_MARKERS = {"surface": "o", "ray": "^", "pixel": "s"}
VIEW_LINES = ("-", "--", ":", "-.")


def kernel_of(v):
    # Point sampling and supersampling sample P_h whatever the kernel (core/render/render.cpp,
    # `filter`); clamp takes its width from the kernel, Gauss, adaptive and octave integrate over
    # it.
    if v.get("mode") in ("gauss", "adaptive", "clamp", "octave"):
        return v.get("kernel", "surface")
    return "none"


def scatter_frame(ax, v, x, e):
    # One marker a frame as a line of one point: the same marker as a scatter of area s (points^2)
    # at markersize sqrt(s), at a fraction of a scatter's cost (a chart of 95 frames drew 570).
    kernel = kernel_of(v)
    marker = KERNEL_MARKERS.get(kernel, "D")
    if kernel == "pixel":
        ax.plot([x], [e], linestyle="none", marker=marker, markersize=math.sqrt(24),
                markerfacecolor="none", markeredgecolor=colour(v), markeredgewidth=1.2, zorder=3)
    else:
        ax.plot([x], [e], linestyle="none", marker=marker if kernel != "none" else "D",
                markersize=math.sqrt(18), color=colour(v), markeredgewidth=1.25, zorder=3)


def chart_tradeoff(report, folder):
    frames = [v for v in report["variants"] if v.get("accuracy") and rmse(v) > 0]
    if not frames:
        return
    # One Pareto front per view: frames are only comparable against the same reference.
    views = []
    for v in frames:
        if v["compared_with"] not in views:
            views.append(v["compared_with"])
    # The whole frame; its far half, where aliasing lives; and its interior: one ray a pixel
    # aliases the silhouettes whatever the texture filter does, and the interior shows what the
    # filter alone buys.
    parts = [("whole", "RMSE, whole frame"), ("far", "RMSE, far half")]
    if all("interior" in v["accuracy"] and rmse(v, "interior") > 0 for v in frames):
        parts.append(("interior", "RMSE, interior pixels"))
    fig, axes = plt.subplots(len(parts), 2, figsize=(12, 4.6 * len(parts)), squeeze=False)
    for row, (part, ylabel) in enumerate(parts):
        for col, (cost, label) in enumerate((
            (cpu_seconds, "CPU seconds summed over workers"),
            (evals_per_pixel, "texture evaluations per textured pixel"),
        )):
            ax = axes[row][col]
            for k, view in enumerate(views):
                group = [v for v in frames if v["compared_with"] == view]
                points = [(cost(v), rmse(v, part)) for v in group]
                for v, (x, e) in zip(group, points):
                    scatter_frame(ax, v, x, e)
                front = pareto(points)
                ax.step([points[i][0] for i in front], [points[i][1] for i in front],
                        where="post", color="black", linewidth=1, zorder=2,
                        linestyle=VIEW_LINES[k % len(VIEW_LINES)],
                        label=f"Pareto front against {view}")
                for i in front:
                    ax.annotate(group[i]["name"], points[i], fontsize=6, xytext=(3, 3),
                                textcoords="offset points")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel(label)
            ax.set_ylabel(ylabel)
            ax.grid(True, alpha=0.3)
    legend = axes[0][1]
    for mode, c in MODE_COLOURS.items():
        legend.scatter([], [], color=c, marker="D", s=18, label=f"mode {mode}")
    kernels = sorted({kernel_of(v) for v in frames} - {"none"})
    for kernel in kernels:
        if kernel == "pixel":
            legend.scatter([], [], facecolors="none", edgecolors="black", s=24,
                           marker=KERNEL_MARKERS[kernel], label="kernel pixel (hollow)")
        else:
            legend.scatter([], [], color="black", s=18, marker=KERNEL_MARKERS.get(kernel, "D"),
                           label=f"kernel {kernel}")
    legend.scatter([], [], color="black", marker="D", s=18,
                   label="no kernel (point, supersample)")
    # Below the panels, where it hides no point.
    handles, labels = legend.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=5, fontsize=7)
    fig.suptitle(f"{job_name(report)}: error against cost, one point a frame")
    fig.tight_layout(rect=(0, 0.05, 1, 0.98))
    save(fig, folder, "chart_tradeoff")


def chart_tiles(report, folder):
    frames = [v for v in report["variants"] if v.get("attempts")]
    for suffix, page in pages(frames, FRAMES_A_PAGE):
        chart_tiles_page(report, folder, page, "chart_tiles" + suffix)


def chart_tiles_page(report, folder, frames, chart):
    data = [[1e3 * a["render_seconds"] for a in v["attempts"] if a.get("state") == "done"]
            for v in frames]
    if not any(data):
        return
    workers = (report.get("farm") or {}).get("workers") or []
    fig, (left, right) = plt.subplots(
        1, 2, figsize=(11, 1.2 + 0.22 * len(frames)),
        gridspec_kw={"width_ratios": [3, 1]})
    left.boxplot([d if d else [math.nan] for d in data], vert=False,
                 labels=[v["name"] for v in frames], flierprops={"markersize": 2})
    left.set_xscale("log")
    left.set_xlabel("render time of one tile, ms")
    left.invert_yaxis()
    ids = [w["id"] for w in workers]
    rate = [1e-6 * number(w.get("pixels_per_second")) for w in workers]
    right.barh(np.arange(len(ids)), rate, color="#1f77b4")
    right.set_yticks(np.arange(len(ids)), [f"{i}\n{w['tiles']} tiles" for i, w in zip(ids, workers)])
    right.set_xlabel("Mpixels a second of render time")
    fig.suptitle(f"{job_name(report)}: tiles and workers")
    fig.tight_layout()
    save(fig, folder, chart)


def chart_tolerance(report, folder):
    groups = {}
    for v in report["variants"]:
        if v.get("mode") != "adaptive" or v.get("own_camera"):
            continue
        key = (v.get("kernel"), v.get("weight"), v.get("depth"), v.get("spread"), v.get("budget"))
        groups.setdefault(key, []).append(v)
    groups = {k: g for k, g in groups.items() if len({v["tolerance"] for v in g}) > 1}
    if not groups:
        return
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    for key, group in groups.items():
        group.sort(key=lambda v: v["tolerance"])
        t = np.array([v["tolerance"] for v in group])
        e = np.array([evals_per_pixel(v) for v in group])
        slope = np.polyfit(np.log(t), np.log(e), 1)[0]
        label = f"{key[0]} {key[1]} depth {key[2]:g} spread {key[3]:g}: evaluations ~ tol^{slope:.2f}"
        line = left.plot(t, e, "o-", label=label)[0]
        errors = np.array([rmse(v) for v in group])
        if np.all(np.isfinite(errors)) and np.all(errors > 0):
            s = np.polyfit(np.log(t), np.log(errors), 1)[0]
            right.plot(t, errors, "o-", color=line.get_color(), label=f"RMSE ~ tol^{s:.2f}")
    for ax in (left, right):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("tolerance")
        ax.grid(True, alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=6)
    left.set_ylabel("evaluations per textured pixel")
    right.set_ylabel("RMSE against the reference")
    fig.suptitle(f"{job_name(report)}: adaptive quadrature against its tolerance")
    fig.tight_layout()
    save(fig, folder, "chart_tolerance")


def read_map(report, folder, name, kind):
    maps = report["maps"]
    path = os.path.join(folder, maps.get("folder", "maps"), f"{name}.{kind}.f32")
    if not os.path.exists(path):
        return None
    values = np.fromfile(path, dtype="<f4")
    return values.reshape(maps["height"], maps["width"])


def map_grid(report, folder, frames, kind, title, name, norm_for, cmap, label):
    images = [(v, read_map(report, folder, v["name"], kind)) for v in frames]
    images = [(v, m) for v, m in images if m is not None]
    if not images:
        return
    # One colour scale over every page, so that the pages compare.
    norm = norm_for([m for _, m in images])
    for suffix, page in pages(images, MAPS_A_PAGE):
        map_grid_page(report, folder, page, title, name + suffix, norm, cmap, label)


# A page of maps is one raster, as the labelled contact sheet is: each map at its own size (or a
# whole multiple of it, at least MAP_CELL pixels wide), coloured by the shared scale, under a row
# for its frame's name, with one colour bar beside the grid. One image to draw, where an axes a
# map took 0.6 s a page of 36.
MAP_CELL = 240
MAP_TITLE = 28  # pixels above the grid for the page's title
MAP_BAR = 110  # pixels right of the grid for the colour bar and its label


def map_grid_page(report, folder, images, title, name, norm, cmap, label):
    columns = contact_sheet_columns(len(images))
    height, width = images[0][1].shape
    zoom = max(1, math.ceil(MAP_CELL / max(1, width)))
    cell_w, cell_h = width * zoom, height * zoom
    grid_w, grid_h = contact_sheet_size(len(images), cell_w, cell_h)
    total_w, total_h = grid_w + MAP_BAR, grid_h + MAP_TITLE
    canvas = np.full((total_h, total_w, 3), 255, dtype=np.uint8)
    mapper = matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap)
    fig = raster_figure(total_w, total_h)
    points = label_points(cell_w, [v["name"] for v, _ in images], 7.0)
    for i, (v, m) in enumerate(images):
        x, y = contact_sheet_cell(i, columns, cell_w, cell_h)
        y += MAP_TITLE
        rgba = mapper.to_rgba(m, bytes=True)  # a value the scale masks (NaN, or <= 0 on a log
        rgb = np.where(rgba[:, :, 3:] > 0, rgba[:, :, :3], 255)  # scale) is left white
        rgb = np.repeat(np.repeat(rgb, zoom, axis=0), zoom, axis=1)
        canvas[y + SHEET_LABEL:y + SHEET_LABEL + cell_h, x:x + cell_w] = rgb
        fig.text((x + cell_w / 2) / total_w, 1.0 - (y + SHEET_LABEL / 2) / total_h, v["name"],
                 ha="center", va="center", fontsize=points)
    fig.figimage(canvas, 0, 0, origin="upper", zorder=-1)  # under the colour bar's axes
    bar = fig.add_axes((
        (grid_w + 12) / total_w, 0.1 * grid_h / total_h, 14 / total_w, 0.8 * grid_h / total_h))
    fig.colorbar(mapper, cax=bar, label=label)
    fig.text(0.5, 1.0 - (MAP_TITLE / 2) / total_h, f"{job_name(report)}: {title}", ha="center",
             va="center", fontsize=10)
    # The maps are pictures, not drawings: an SVG would only wrap the same raster, at twice the
    # time.
    save(fig, folder, name, svg=False, dpi=SHEET_DPI)


def evaluation_maps(report, folder):
    frames = [v for v in report["variants"] if v.get("mode") == "adaptive"]

    def norm(maps):
        top = max(float(m.max()) for m in maps)
        return LogNorm(vmin=1, vmax=max(top, 2))

    map_grid(report, folder, frames, "evaluations",
             "texture evaluations per pixel (adaptive frames)", "evaluation_maps", norm,
             "viridis", "evaluations (log scale)")


def error_maps(report, folder):
    frames = [v for v in report["variants"] if v.get("compared_with")]

    def norm(maps):
        # One scale for every frame, so that they compare; the 99.9th percentile keeps a few
        # silhouette pixels from washing the rest out.
        top = max(float(np.percentile(m, 99.9)) for m in maps)
        return matplotlib.colors.Normalize(vmin=0, vmax=max(top, 1e-6))

    map_grid(report, folder, frames, "error",
             "largest channel error against the reference", "error_maps", norm, "magma",
             "|frame - reference|, max over RGB")


# The labelled contact sheet: the C++ sheet's grid (master/images.cpp: contact_sheet_columns, gaps
# of 4 pixels, previews at their own size) with a row of SHEET_LABEL pixels above each panel for
# its variant's name, so that a reader need not count panels. Sizes in pixels, exactly: the figure
# is SHEET_DPI dots an inch and holds the previews unscaled.
SHEET_GAP = 4
SHEET_LABEL = 16
SHEET_DPI = 100
SHEETS_A_PAGE = 64


def contact_sheet_columns(count):
    return 3 if count % 3 == 0 else max(1, math.ceil(math.sqrt(count)))


def contact_sheet_size(count, cell_w, cell_h):
    """(width, height) in pixels of the labelled sheet of `count` panels of cell_w x cell_h."""
    columns = contact_sheet_columns(count)
    rows = math.ceil(count / columns)
    return (columns * cell_w + (columns + 1) * SHEET_GAP,
            rows * (SHEET_LABEL + cell_h) + (rows + 1) * SHEET_GAP)


def contact_sheet_cell(i, columns, cell_w, cell_h):
    """(x, y) in pixels of panel i's label row, its image below it, on the labelled sheet."""
    return (SHEET_GAP + (i % columns) * (cell_w + SHEET_GAP),
            SHEET_GAP + (i // columns) * (SHEET_LABEL + cell_h + SHEET_GAP))


def raster_figure(width, height):
    """A figure of exactly width x height pixels at SHEET_DPI. A quarter pixel more: the canvas
    truncates width x dpi, and 18.24 in x 100 is 1823.99..."""
    return plt.figure(figsize=((width + 0.25) / SHEET_DPI, (height + 0.25) / SHEET_DPI),
                      dpi=SHEET_DPI)


def label_points(cell_w, names, largest):
    """The font size at which the longest name fits a panel's width (about 0.6 em a character),
    at most `largest` points."""
    longest = max(len(n) for n in names)
    return min(largest, 0.95 * cell_w / (0.6 * longest) * 72.0 / SHEET_DPI)


def contact_sheet_labelled(report, folder):
    # The variants, as on the C++ sheet: the reference stands beside them as its own image.
    frames = [v for v in report["variants"] if not v.get("reference")]
    # At most SHEETS_A_PAGE panels a file (pages _2, _3, ... as the charts'): a sheet of every
    # frame of a large job would be gigabytes in memory and past matplotlib's 2^16 pixels a side.
    for suffix, page in pages(frames, SHEETS_A_PAGE):
        if page:
            contact_sheet_page(folder, page, "contact_sheet_labelled" + suffix)


def contact_sheet_page(folder, frames, name):
    previews = [(v["name"], plt.imread(os.path.join(folder, v["preview"]))) for v in frames]
    cell_w = max(p.shape[1] for _, p in previews)
    cell_h = max(p.shape[0] for _, p in previews)
    columns = contact_sheet_columns(len(previews))
    width, height = contact_sheet_size(len(previews), cell_w, cell_h)
    # White gaps and label rows, as the C++ sheet's gaps; 8 bits a channel, as the previews.
    canvas = np.full((height, width, 3), 255, dtype=np.uint8)
    fig = raster_figure(width, height)
    points = label_points(cell_w, [n for n, _ in previews], 8.0)
    for i, (label, preview) in enumerate(previews):
        x, y = contact_sheet_cell(i, columns, cell_w, cell_h)
        h, w = preview.shape[:2]
        # imread gives an 8-bit PNG as floats k / 255: back to its bytes exactly.
        canvas[y + SHEET_LABEL:y + SHEET_LABEL + h, x:x + w] = np.rint(
            preview[:, :, :3] * 255.0).astype(np.uint8)
        fig.text((x + cell_w / 2) / width, 1.0 - (y + SHEET_LABEL / 2) / height, label,
                 ha="center", va="center", fontsize=points)
    fig.figimage(canvas, 0, 0, origin="upper")
    # No tight bounding box: the file is exactly width x height pixels (tests/report_test.cpp).
    save(fig, folder, name, dpi=SHEET_DPI)

def draw(charts, *args):
    """Draws each chart on its own: one that fails is a warning naming it, and the rest are still
    drawn. Returns the number that failed."""
    failed = 0
    for chart in charts:
        try:
            chart(*args)
        except Exception as e:  # noqa: BLE001 - any failure of one chart is reported, not fatal
            plt.close("all")
            print(f"charts.py: warning: {chart.__name__} was not drawn: {type(e).__name__}: {e}",
                  file=sys.stderr)
            failed += 1
    return failed


def run(folder):
    with open(os.path.join(folder, "report.json")) as f:
        report = json.load(f)
    return draw((chart_time, chart_tradeoff, chart_tiles, chart_tolerance, evaluation_maps,
                 error_maps, contact_sheet_labelled), report, folder)


def compare(folder):
    with open(os.path.join(folder, "comparison.json")) as f:
        comparison = json.load(f)
    return draw((comparison_time, comparison_scaling), comparison, folder)


def frame_names(runs):
    names = []
    for r in runs:
        for fr in r["frames"]:
            if fr["name"] not in names:
                names.append(fr["name"])
    return names


def comparison_time(comparison, folder):
    runs = comparison["runs"]
    for suffix, names in pages(frame_names(runs), FRAMES_A_PAGE):
        comparison_time_page(runs, names, folder, "comparison_time" + suffix)


def comparison_time_page(runs, names, folder, chart):
    y = np.arange(len(names))
    height = 0.8 / max(1, len(runs))
    fig, ax = plt.subplots(figsize=(8, 1.2 + 0.25 * len(names) * max(1, len(runs)) ** 0.5))
    for k, r in enumerate(runs):
        wall = {fr["name"]: number(fr["wall_seconds"]) for fr in r["frames"]}
        ax.barh(y + k * height, [wall.get(n, math.nan) for n in names], height=height,
                label=f"run {k + 1}: {r['dir']} ({r['width']}x{r['height']}, "
                      f"{r['workers']} workers)")
    ax.set_yticks(y + 0.4 - height / 2, names)
    ax.invert_yaxis()
    ax.set_xscale("log")
    ax.set_xlabel("frame wall time, s")
    ax.legend(fontsize=6)
    fig.tight_layout()
    save(fig, folder, chart)


def comparison_scaling(comparison, folder):
    runs = comparison["runs"]
    names = frame_names(runs)
    pixels = {r["pixels"] for r in runs}
    threads = {r["threads"] for r in runs}
    panels = [(key, label) for key, values, label in
              (("pixels", pixels, "pixels"), ("threads", threads, "worker threads"))
              if len(values) > 1]
    if not panels:
        return
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4.5), squeeze=False)
    for ax, (key, label) in zip(axes.flat, panels):
        # Time against one quantity among runs that agree in the other, never mixing the two.
        other = "threads" if key == "pixels" else "pixels"
        for n in names:
            groups = {}
            for r in runs:
                for fr in r["frames"]:
                    if fr["name"] == n and number(fr["wall_seconds"]) > 0:
                        groups.setdefault(r[other], []).append((r[key], number(fr["wall_seconds"])))
            for value, points in groups.items():
                if len({x for x, _ in points}) < 2:
                    continue
                points.sort()
                xs = np.array([x for x, _ in points], dtype=float)
                ts = np.array([t for _, t in points])
                slope = np.polyfit(np.log(xs), np.log(ts), 1)[0]
                ax.plot(xs, ts, "o-", label=f"{n} ({other} {value}): time ~ {label}^{slope:.2f}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("frame wall time, s")
        ax.grid(True, alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=6)
    fig.suptitle("How cost grows")
    fig.tight_layout()
    save(fig, folder, "comparison_scaling")


def main(argv):
    if len(argv) != 3 or argv[1] not in ("run", "compare"):
        print(__doc__, file=sys.stderr)
        return 2
    failed = (run if argv[1] == "run" else compare)(argv[2])
    # 3: some charts were not drawn (the warnings above name them); the others are.
    return 3 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
