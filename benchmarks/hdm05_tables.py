"""Tables for the HDM05 section of benchmarks/VIDEO_RESULTS.md (and README's measured figures)
from the JSON files of benchmarks/run_hdm05_eval.sh (``<variant>_pfv_single_frame_*.json``, if
there, are the pfv runs made before its motion windows, with benchmarks/pfv_single_frame.toml).

    .venv/bin/python benchmarks/hdm05_tables.py [out/hdm]

Per database variant and noise level: per class, pfv, ch5 (the seed's configuration) and the
naive baseline of each run (the unweighted mean of the K = 256 neighbours that run's solve
fitted), mean joint error in cm over the run's views, with the goals' ratios.
"""

import json
import sys
from pathlib import Path

import numpy as np

SEED_AVERAGE = 3.631  # Tab. 5.1, case 2: average over its classes and 370 views, cm
VARIANTS = {
    "actor_out": "actor held out (bd)",
    "take_out": "take held out",
    "hdmonly_take_out": "take held out, HDM05 only in the knowledge base (the seed's setup)",
}


def per_class(result: dict, key: str) -> dict:
    """{class: mean over the rows (views) of ``key``} for one run."""
    by: dict = {}
    for r in result["rows"]:
        by.setdefault(r["label"], []).append(r[key])
    return {k: float(np.mean(v)) for k, v in sorted(by.items())}


def table(folder: Path, variant: str, noise: str) -> list[str]:
    runs = {}
    for cfg in ("pfv", "ch5"):
        p = folder / f"{variant}_{cfg}_n{noise}.json"
        if p.is_file():
            runs[cfg] = json.loads(p.read_text())
    if "pfv" not in runs:
        return []
    views = sorted({(r["azimuth"], r["elevation"]) for r in runs["pfv"]["rows"]})
    pfv, base = per_class(runs["pfv"], "error_cm"), per_class(runs["pfv"], "baseline_error_cm")
    ch5 = per_class(runs["ch5"], "error_cm") if "ch5" in runs else {}
    ch5_base = per_class(runs["ch5"], "baseline_error_cm") if "ch5" in runs else {}
    has_knn = "knn_baseline_error_cm" in runs["pfv"]["rows"][0]
    knn = per_class(runs["pfv"], "knn_baseline_error_cm") if has_knn else {}
    shown = ", ".join(f"{a:g}/{e:g}" for a, e in views)
    lines = [
        f"**{VARIANTS[variant]}, noise {noise} px** (views azimuth/elevation {shown}), cm:",
        "",
        "| class | pfv | ch5 | baseline (pfv's 256) | baseline (ch5's 256) | kNN baseline (256 "
        "nearest) | pfv / ch5 | pfv / baseline | pfv / kNN baseline |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]

    def fmt(d, k):
        return f"{d[k]:.2f}" if k in d else "–"

    def ratio(a, b, k):
        return f"{a[k] / b[k]:.2f}" if k in a and k in b else "–"

    for c in pfv:
        lines.append(
            f"| {c} | {fmt(pfv, c)} | {fmt(ch5, c)} | {fmt(base, c)} | {fmt(ch5_base, c)} "
            f"| {fmt(knn, c)} | {ratio(pfv, ch5, c)} | {ratio(pfv, base, c)} "
            f"| {ratio(pfv, knn, c)} |"
        )
    mean = {
        name: float(np.mean(list(d.values())))
        for name, d in (
            ("pfv", pfv),
            ("ch5", ch5),
            ("base", base),
            ("ch5_base", ch5_base),
            ("knn", knn),
        )
        if d
    }
    nan = float("nan")
    lines.append(
        f"| **mean ({len(pfv)} classes)** | **{mean['pfv']:.2f}** | "
        f"{mean.get('ch5', float('nan')):.2f} | {mean['base']:.2f} | "
        f"{mean.get('ch5_base', nan):.2f} | {mean.get('knn', nan):.2f} | "
        f"{mean['pfv'] / mean.get('ch5', nan):.2f} | {mean['pfv'] / mean['base']:.2f} | "
        f"{mean['pfv'] / mean.get('knn', nan):.2f} |"
    )
    n_ch5 = sum(pfv[c] <= 0.8 * ch5[c] for c in pfv if c in ch5)
    n_base = sum(pfv[c] <= 0.8 * base[c] for c in pfv)
    n_knn = sum(pfv[c] <= 0.8 * knn[c] for c in pfv if c in knn)
    lines += [
        "",
        f"Goals: pfv ≤ 0.8× ch5 on {n_ch5} of {len(pfv)} classes; pfv ≤ 0.8× baseline on "
        f"{n_base} of {len(pfv)}"
        + (f" (≤ 0.8× the kNN baseline on {n_knn})" if knn else "")
        + f"; mean {mean['pfv']:.2f} cm vs the seed's 3.63 "
        f"({mean['pfv'] / SEED_AVERAGE:.2f}×). fps (mean per view): pfv "
        f"{runs['pfv']['summary'][str(float(noise))]['fps']:.1f}"
        + (
            f", ch5 {runs['ch5']['summary'][str(float(noise))]['fps']:.1f}" if "ch5" in runs else ""
        ),
        "",
    ]
    return lines


def wide_table(folder: Path, suffix: str = "n0") -> list[str]:
    """One row per class: pfv / ch5 / baseline (pfv's retrieval) for every variant run with
    ``suffix`` (``n0``: noise 0 at elevation 40, ``n0_el0``: at elevation 0)."""
    cols, data = [], {}
    for variant in VARIANTS:
        for cfg in ("pfv", "pfv_single_frame", "ch5"):
            p = folder / f"{variant}_{cfg}_{suffix}.json"
            if p.is_file():
                r = json.loads(p.read_text())
                data[(variant, cfg)] = per_class(r, "error_cm")
                if cfg == "pfv":
                    data[(variant, "base")] = per_class(r, "baseline_error_cm")
                    if "knn_baseline_error_cm" in r["rows"][0]:
                        data[(variant, "knn")] = per_class(r, "knn_baseline_error_cm")
        kinds = ("pfv", "pfv_single_frame", "ch5", "base", "knn")
        cols += [(variant, c) for c in kinds if (variant, c) in data]
    if not cols:
        return []
    short = {"actor_out": "actor out", "take_out": "take out", "hdmonly_take_out": "HDM05 only"}
    label = {"base": "baseline", "knn": "kNN baseline", "pfv_single_frame": "pfv 1-frame"}
    head = " | ".join(f"{short[v]}: {label.get(c, c)}" for v, c in cols)
    lines = [f"| class | {head} |", "|---|" + "---:|" * len(cols)]
    classes = sorted(data[cols[0]])
    for k in classes:
        lines.append(f"| {k} | " + " | ".join(f"{data[c][k]:.2f}" for c in cols) + " |")
    means = [float(np.mean([data[c][k] for k in classes])) for c in cols]
    lines.append("| **mean** | " + " | ".join(f"**{m:.2f}**" for m in means) + " |")
    return lines


def main(folder: Path) -> None:
    for suffix in ("n0", "n0_el0"):
        print("\n".join(wide_table(folder, suffix)) + "\n")
    for variant in VARIANTS:
        for noise in ("0", "2"):
            print("\n".join(table(folder, variant, noise)))


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out/hdm"))
