"""Markdown tables of the leave-one-tile-out results, beside the paper's numbers.

    python scripts/results_tables.py results/loto.json [results/loto-paper-recipe.json]
"""

from __future__ import annotations

import json
import sys

# Santos et al., Tables 2 and 4 (pixel scores on their two Douro test images)
PAPER_2CLASS = {"by-colour": "90.05 % (92.4 / 87.7), F1 0.934 / 0.942",
                "plus-colour": "86.9 % (89.6 / 84.2)"}
PAPER_4CLASS_PRECISION = {"vineyard": "94.0 / 85.8", "trees": "57.8 / 42.0", "road": "31.6 / 40.0",
                          "other": "77.2 / 93.4"}


def pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def main(paths: list[str]) -> int:
    rows = []
    for p in paths:
        # entries with a (sigma, threshold) pair come from the threshold sweep: not tabled here
        rows += [r for r in json.load(open(p)) if not isinstance(r["smooth_sigma"], list)]
    print("| descriptor | classes | recipe | smoothing | pixel accuracy | vineyard vs rest: accuracy | precision | "
          "recall | F1 | paper (2-class pixel accuracy) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        v = r["pooled"]["vineyard"]
        recipe = f"purity {r.get('purity', '?')}"
        print(f"| {r['descriptor']} | {r['classes']} | {recipe} | σ = {r['smooth_sigma']:g} px | "
              f"{pct(r['pooled']['accuracy'])} | {pct(v['accuracy'])} | {v['precision']:.3f} | {v['recall']:.3f} | "
              f"{v['f1']:.3f} | {PAPER_2CLASS.get(r['descriptor'], '') if r['classes'] == 2 else ''} |")
    print()
    for r in rows:
        print(f"**{r['descriptor']}, {r['classes']} classes, σ = {r['smooth_sigma']:g} px, purity "
              f"{r.get('purity', '?')}**: held-out tile → pixel accuracy / vineyard F1: "
              + "; ".join(f"{t} {pct(s['accuracy'])} / {s['vineyard']['f1']:.2f}" for t, s in r["per_tile"].items()))
        print()
    for r in rows:
        if r["classes"] != 4:
            continue
        print(f"4 classes, {r['descriptor']}, σ = {r['smooth_sigma']:g} px (pooled over the four held-out tiles):")
        print()
        print("| class | TP | FP | FN | precision (paper's 'accuracy') | recall | F1 | paper precision, image 1 / 2 |")
        print("|---|---|---|---|---|---|---|---|")
        for name, c in r["pooled"]["classes"].items():
            print(f"| {name} | {c['tp']} | {c['fp']} | {c['fn']} | {c['precision']:.3f} | {c['recall']:.3f} | "
                  f"{c['f1']:.3f} | {PAPER_4CLASS_PRECISION.get(name, '')} |")
        labels = r["pooled"]["confusion"]["labels"]
        print()
        print("| truth \\ predicted | " + " | ".join(labels) + " |")
        print("|---|" + "---|" * len(labels))
        for name, row in zip(labels, r["pooled"]["confusion"]["matrix"]):
            print(f"| {name} | " + " | ".join(str(v) for v in row) + " |")
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:] or ["results/loto.json"]))
