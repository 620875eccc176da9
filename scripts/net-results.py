#!/usr/bin/env python3
"""Markdown tables for docs/results.md from FabricNet's metadata and evaluation JSONs.

usage: scripts/net-results.py WEIGHTS.json CLEAN.json DEGRADED.json [COMPARE_DIR]
"""
import json
import sys

meta = json.load(open(sys.argv[1]))
clean = json.load(open(sys.argv[2]))
degraded = json.load(open(sys.argv[3]))
names = ["plain", "twill", "twill-90", "satin", "satin-90"]

print("| epoch | train loss | validation loss | validation pattern accuracy | samples/s | minutes |")
print("|---|---|---|---|---|---|")
for r in meta["history"]:
    print(f"| {r['epoch']} | {r['train_loss']:.4f} | {r['val_loss']:.4f} | {100*r['val_accuracy']:.1f}% | {r['samples_per_s']:.1f} | {r['seconds']/60:.1f} |")
print()
print(f"Test set: {clean['samples']} samples. Pattern accuracy {100*clean['pattern_accuracy']:.2f}% on clean views, "
      f"{100*degraded['pattern_accuracy']:.2f}% on degraded views; {clean['ms_per_sample']:.2f} ms per sample in batches of 64.")
print()
print("Confusion on clean views (rows: true pattern, columns: predicted):")
print()
print("| | " + " | ".join(names) + " |")
print("|---|" + "---|" * len(names))
for n, row in zip(names, clean["confusion"]):
    print(f"| {n} | " + " | ".join(str(v) for v in row) + " |")
print()
print("| parameter | unit | MAE clean | MAE degraded | mean predictor |")
print("|---|---|---|---|---|")
for c, d in zip(clean["params"], degraded["params"]):
    print(f"| {c['name']} | {c['unit']} | {c['mae']:.4f} | {d['mae']:.4f} | {c['mean_predictor_mae']:.4f} |")
if len(sys.argv) > 4:
    base = sys.argv[4]
    print()
    print("| trained | test views | pattern accuracy | warp density MAE | warp roughness MAE | warp k_d[0] MAE |")
    print("|---|---|---|---|---|---|")
    for mode, label in [("aug", "with augmentation"), ("noaug", "clean renders only")]:
        for views in ["clean", "degraded"]:
            e = json.load(open(f"{base}/{mode}-{views}.json"))
            p = {x["name"]: x["mae"] for x in e["params"]}
            print(f"| {label} | {views} | {100*e['pattern_accuracy']:.1f}% | {p['warp.density']:.1f} | {p['warp.roughness']:.4f} | {p['warp.diffuse[0]']:.4f} |")
