"""Learning curves of Rust learner runs and reference runs in one figure, per update, and a table.

    python reference/compare.py --run rust "Rust, clip 10" runs/R \
        --run reference "reference, clip 10" reference/runs/P \
        --out docs/learning-check/studio-a3c.png [--title TEXT] [--per-target]

`--run KIND LABEL DIR` (repeatable): KIND `rust` reads the run directory's `eval.csv` (greedy
success per checkpoint) and `learner.csv` (per-step entropy, training success); KIND `reference`
reads the reference run's `eval.csv` and `train.csv`. Draws the three side by side against
learner updates and prints the evaluations as a markdown table, one column per run. With
`--per-target`, a second row draws each target's greedy success (the `sr_<target>` columns of
`eval.csv`), one panel per target.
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


# Column names of each kind of run: greedy success, per-step entropy, training success, smoothing.
KINDS = {
    "rust": ("learner.csv", "success_rate", "entropy_per_step", "training_success", 20),
    "reference": ("train.csv", "overall_success", "entropy", "train_success", 10),
}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", nargs=3, action="append", required=True, metavar=("KIND", "LABEL", "DIR"),
                        help="a run to draw: KIND is rust or reference")
    parser.add_argument("--out", type=Path, required=True, help="the PNG to write")
    parser.add_argument("--title", default="")
    parser.add_argument("--eval-episodes", type=int, default=500, help="episodes per evaluation, for the title")
    parser.add_argument("--per-target", action="store_true",
                        help="add a row of each target's greedy success (eval.csv's sr_ columns)")
    args = parser.parse_args()

    runs, targets = [], []
    for kind, label, directory in args.run:
        if kind not in KINDS:
            parser.error(f"--run KIND must be rust or reference, got {kind!r}")
        train_file, success, entropy, training, window = KINDS[kind]
        directory = Path(directory)
        evals = read(directory / "eval.csv")
        train = read(directory / train_file)
        runs.append((label, kind, column(evals, "updates", success),
                     column(train, "updates", entropy), smooth(*column(train, "updates", training), window)))
        targets.append({name[3:]: column(evals, "updates", name)
                        for name in (evals[0].keys() if evals else []) if name.startswith("sr_")})

    names = list(dict.fromkeys(t for run in targets for t in run))
    if args.per_target and not names:
        parser.error("--per-target: no sr_<target> columns in the runs' eval.csv")
    rows = 2 if args.per_target else 1
    columns = max(3, len(names)) if args.per_target else 3
    fig, grid = plt.subplots(rows, columns, figsize=(5 * columns, 4.2 * rows), squeeze=False)
    axes = grid[0]
    for ax in axes[3:]:
        ax.axis("off")
    if args.per_target:
        for ax in grid[1][len(names):]:
            ax.axis("off")
        for ax, name in zip(grid[1], names):
            for (label, kind, *_), per_target in zip(runs, targets):
                if name in per_target:
                    ax.plot(*per_target[name], "o-" if kind == "rust" else "s--", markersize=3, label=label)
            ax.set_title(f"greedy success: {name}")
            ax.set_ylabel("success rate")
            ax.set_xlabel("learner updates (episodes)")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    for label, kind, greedy, entropy, training in runs:
        marker = "o-" if kind == "rust" else "s--"
        axes[0].plot(*greedy, marker, markersize=3, label=label)
        axes[1].plot(*entropy, label=label)
        axes[2].plot(*training, label=label)
    axes[0].set_title(f"greedy success, {args.eval_episodes} episodes")
    axes[0].set_ylabel("success rate")
    axes[1].axhline(1.0986, color="grey", linestyle=":", label="ln 3 (uniform)")
    axes[1].set_title("policy entropy per agent step")
    axes[1].set_ylabel("nats")
    axes[2].set_title("training success (sampled actions), smoothed")
    axes[2].set_ylabel("success rate")
    for ax in axes[:3]:
        ax.set_xlabel("learner updates (episodes)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if args.title:
        fig.suptitle(args.title)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)

    by_run = [{int(u): y for u, y in zip(*greedy)} for _, _, greedy, _, _ in runs]
    every = sorted(set().union(*by_run))
    print("| updates | " + " | ".join(label for label, *_ in runs) + " |")
    print("|---" * (len(runs) + 1) + "|")
    for u in every:
        cells = [f"{table[u]:.1%}" if u in table else "" for table in by_run]
        print(f"| {u:,} | " + " | ".join(cells) + " |")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
