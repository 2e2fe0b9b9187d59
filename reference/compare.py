"""One figure of the Rust learner's run and the reference's, per update, and a table.

    python reference/compare.py --rust runs/R --reference reference/runs/P \
        --out docs/learning-check/studio-a3c-seed1.png [--title TEXT]

Reads the Rust run directory's `eval.csv` (greedy success per checkpoint) and `learner.csv`
(per-step entropy, training success) and the reference run's `eval.csv` and `train.csv`, draws
the three side by side against learner updates, and prints the evaluations as a markdown table.
"""

import argparse
import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read(path: Path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def column(rows, x, y):
    xs, ys = [], []
    for r in rows:
        try:
            xs.append(float(r[x]))
            ys.append(float(r[y]))
        except (KeyError, ValueError):
            continue
    return xs, ys


def smooth(xs, ys, window):
    out = []
    for i in range(len(ys)):
        part = ys[max(0, i - window + 1) : i + 1]
        out.append(sum(part) / len(part))
    return xs, out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rust", type=Path, required=True, help="the Rust run directory")
    parser.add_argument("--reference", type=Path, required=True, help="the reference run directory")
    parser.add_argument("--out", type=Path, required=True, help="the PNG to write")
    parser.add_argument("--title", default="")
    args = parser.parse_args()

    rust_eval = read(args.rust / "eval.csv")
    rust_train = read(args.rust / "learner.csv")
    ref_eval = read(args.reference / "eval.csv")
    ref_train = read(args.reference / "train.csv")

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    ax = axes[0]
    ax.plot(*column(rust_eval, "updates", "success_rate"), "o-", label="Rust learner (candle)")
    ax.plot(*column(ref_eval, "updates", "overall_success"), "s-", label="PyTorch reference")
    ax.set_title("greedy success, 500 episodes")
    ax.set_ylabel("success rate")
    ax = axes[1]
    ax.plot(*column(rust_train, "updates", "entropy_per_step"), label="Rust learner (candle)")
    ax.plot(*column(ref_train, "updates", "entropy"), label="PyTorch reference")
    ax.axhline(1.0986, color="grey", linestyle=":", label="ln 3 (uniform)")
    ax.set_title("policy entropy per agent step")
    ax.set_ylabel("nats")
    ax = axes[2]
    ax.plot(*smooth(*column(rust_train, "updates", "training_success"), 20), label="Rust learner (candle)")
    ax.plot(*smooth(*column(ref_train, "updates", "train_success"), 10), label="PyTorch reference")
    ax.set_title("training success (sampled actions), smoothed")
    ax.set_ylabel("success rate")
    for ax in axes:
        ax.set_xlabel("learner updates (episodes)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if args.title:
        fig.suptitle(args.title)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)

    ref_by_updates = {int(float(r["updates"])): r for r in ref_eval}
    print("| updates | Rust greedy success | reference greedy success |")
    print("|---|---|---|")
    for r in rust_eval:
        u = int(float(r["updates"]))
        other = ref_by_updates.get(u)
        theirs = f"{float(other['overall_success']):.1%}" if other else ""
        print(f"| {u:,} | {float(r['success_rate']):.1%} | {theirs} |")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
