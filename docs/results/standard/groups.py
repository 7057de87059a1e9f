"""Best F1 at slack 2 of E1 evaluations, per group of test sequences.

Usage: python3 groups.py DATASET EVAL [EVAL ...]

DATASET is an experiment's `DIR/dataset`, each EVAL an evaluation directory of its E1 test
split (`DIR/eval/e1-cnn`, or `liquids eval --out`). The groups are the held-out bottle pours
(a narrow neck, a thin stream), the cups' and mugs', and the negative sequences (rendered
without liquid). Printed per EVAL: each group's micro best F1 at slack 2 and its share of all
pixels predicted at t = 0.5, then the best F1 over all sequences, without the negative
sequences, and over the cups and mugs only. Reads `dataset.json` and `sequences.json` (the
per-sequence counts `liquids eval` writes); nothing else.
"""
import json
import sys

SLACK = 2.0
HALF = 50  # threshold index of t = 0.50 (thresholds 0.00, 0.01, ..., 1.00)


def best_f1(correct, predicted, found, truth):
    best = 0.0
    for c, p, f in zip(correct, predicted, found):
        precision = c / p if p else 0.0
        recall = f / truth if truth else 0.0
        if precision + recall > 0:
            best = max(best, 2 * precision * recall / (precision + recall))
    return best


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    with open(sys.argv[1] + "/dataset.json") as f:
        seqs = {s["id"]: s for s in json.load(f)["sequences"]}

    def group(sid):
        s = seqs[sid]
        if not s["liquid"]:
            return "negative"
        return "bottle" if s["sim"].startswith("bottle") else "cup/mug"

    for ev in sys.argv[2:]:
        with open(ev + "/sequences.json") as f:
            per = json.load(f)
        sums = {}
        for p in per:
            c = next(x for x in p["counts"]["counts"] if x["slack"] == SLACK)
            a = sums.setdefault(group(p["sequence"]), {"n": 0, "truth": 0})
            a["n"] += 1
            a["truth"] += c["truth"]
            for k in ("correct", "predicted", "found"):
                a[k] = [u + v for u, v in zip(a.get(k, [0] * len(c[k])), c[k])]

        def pooled(groups):
            keep = [sums[g] for g in groups if g in sums]
            col = lambda k: [sum(v) for v in zip(*(a[k] for a in keep))]
            truth = sum(a["truth"] for a in keep)
            return best_f1(col("correct"), col("predicted"), col("found"), truth)

        half = sum(a["predicted"][HALF] for a in sums.values())
        cells = [
            f"{g} ({a['n']}): {pooled([g]):.3f}, {a['predicted'][HALF] / max(half, 1):.0%} of "
            "predictions at 0.5"
            for g, a in sorted(sums.items())
        ]
        print(f"{ev}: " + "; ".join(cells))
        print(
            f"  all {pooled(sums):.3f}, without the negatives "
            f"{pooled(['bottle', 'cup/mug']):.3f}, cups and mugs only {pooled(['cup/mug']):.3f}"
        )


if __name__ == "__main__":
    main()
