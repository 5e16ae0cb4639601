#!/usr/bin/env python3
"""plot.py - a PNG chart of tinybvh_bench's ratios to Embree HIGH, from its CSV output.

usage: plot.py results.csv results.png

One panel per scene; per system, bars for the build speed (1 thread, all threads) and the
single-thread traversal speed of each ray set, all relative to Embree HIGH in the same run
(> 1: faster than Embree HIGH). The machine lines of the CSV header go into the title.
Needs matplotlib (scripts/setup.sh installs it into the build-venv/ virtual environment).
"""
import csv
import sys

import matplotlib

matplotlib.use("Agg")  # no display needed
import matplotlib.pyplot as plt  # noqa: E402

METRICS = [  # (metric, threads: 1 or "N"), label
    (("build_ms", 1), "build 1T"),
    (("build_ms", "N"), "build all T"),
    (("mrays_primary", 1), "primary"),
    (("mrays_tiled", 1), "tiled"),
    (("mrays_shadow", 1), "shadow"),
    (("mrays_diffuse", 1), "diffuse"),
]


def read(path):
    machine, rows = {}, []
    with open(path, newline="") as f:
        lines = []
        for line in f:
            if line.startswith("#"):
                key, _, value = line[1:].strip().partition(": ")
                machine[key] = value
            else:
                lines.append(line)
    for r in csv.DictReader(lines):
        r["threads"] = int(r["threads"])
        r["value"] = float(r["value"])
        r["ratio"] = float(r["ratio"]) if r["ratio"] else None
        rows.append(r)
    return machine, rows


def main():
    if len(sys.argv) != 3:
        print(__doc__)
        return 2
    machine, rows = read(sys.argv[1])
    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    if not scenes:
        print("plot.py: no records in", sys.argv[1])
        return 1
    fig, axes = plt.subplots(len(scenes), 1, figsize=(14, 4.2 * len(scenes)), squeeze=False)
    for ax, scene in zip(axes[:, 0], scenes):
        sr = [r for r in rows if r["scene"] == scene and r["ratio"] is not None]
        systems = [s for s in dict.fromkeys(r["system"] for r in sr)
                   if any(r["system"] == s and r["metric"].startswith(("build_ms", "mrays")) for r in sr)]
        width = 0.8 / len(METRICS)
        for m, ((metric, th), label) in enumerate(METRICS):
            xs, ys = [], []
            for i, s in enumerate(systems):
                for r in sr:
                    if r["system"] == s and r["metric"] == metric and ((th == 1) == (r["threads"] == 1)):
                        xs.append(i + (m - len(METRICS) / 2 + 0.5) * width)
                        ys.append(r["ratio"])
            ax.bar(xs, ys, width, label=label)
        ax.set_yscale("log")  # ratios: 0.5x and 2x equally far from 1
        ax.axhline(1.0, color="black", linewidth=0.8)
        ax.set_xticks(range(len(systems)))
        ax.set_xticklabels([s.replace("tinybvh ", "") for s in systems], fontsize=8, rotation=30, ha="right")
        ax.set_ylabel("x Embree HIGH")
        ax.set_title(scene, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    axes[0, 0].legend(fontsize=8, ncol=len(METRICS), loc="upper right")
    fig.suptitle("tinybvh_bench: speed relative to Embree HIGH (> 1 faster) - %s, %s threads, %s, %s" % (
        machine.get("cpu", "?"), machine.get("threads", "?"), machine.get("compiler", "?"), machine.get("date", "?")),
        fontsize=10)
    fig.tight_layout()
    fig.savefig(sys.argv[2], dpi=110)
    print("plot.py: wrote", sys.argv[2])
    return 0


if __name__ == "__main__":
    sys.exit(main())
