"""Benchmark: the fast Chamfer-AP evaluator against the literal reference, same run.

A nuScenes-val-sized job (6,019 frames, 9 GT per class per frame, 50 predictions per frame)
of synthetic, nuScenes-like scenes (our own generator, below): dividers and boundaries as
gently curved longitudinal lines, ped crossings as closed rectangles, predictions as noisy
20-point copies of most GT (some with the wrong class, some duplicated) plus random lines.
The reference (tests/reference/eval.py: python loops, shapely resampling, one CD per pair)
is too slow for every frame: it runs on a subset and its time is extrapolated per frame.
`--dims 3` gives every line a z (on a tilted ground plane per frame; each prediction off it
by up to 0.6 m) and scores in 3D, the reference with the baseline's code_size 3.
`--protocol streammapnet` scores the same job by StreamMapNet's protocol (200 points, its
60 x 30 m thresholds), against its literal transcription (tests/reference/streammapnet_eval.py).

    PYTHONPATH=. python scripts/bench_eval.py [--frames 6019] [--reference-frames 50] [--quick]
                                              [--dims 2|3] [--protocol maptr|streammapnet]
"""

from __future__ import annotations

import numpy as np
from benchlib import bench_parser, medians, parse_args, run

from mapdata.eval import evaluate
from mapdata.eval.protocol import PROTOCOLS, load_protocol
from mapdata.eval.resample import resample_polylines
from tests.reference.eval import reference_evaluate
from tests.reference.streammapnet_eval import reference_evaluate_streammapnet

X_MIN, X_MAX, Y_MIN, Y_MAX = -30.0, 30.0, -15.0, 15.0
PER_CLASS = 9
PER_FRAME = 50
QUICK_ARGS = ("--frames", "600", "--reference-frames", "30", "--repeats", "3")
REPORT_ARGS = ("--markdown",)


def _curve(rng: np.random.Generator, y: float, x0: float, x1: float) -> np.ndarray:
    """A gently curved longitudinal line from x0 to x1 around lateral offset y."""
    x = np.linspace(x0, x1, int(rng.integers(8, 30)))
    bend = rng.normal(0.0, 0.002)
    return np.stack([x, y + bend * (x - x0) ** 2 + rng.normal(0.0, 0.02, len(x))], axis=1)


def _longitudinal(rng: np.random.Generator, lateral: np.ndarray) -> list[np.ndarray]:
    """PER_CLASS lines: 3 pieces along x on each of 3 lateral offsets."""
    lines = []
    for y in lateral:
        cuts = np.sort(rng.uniform(X_MIN, X_MAX, 2))
        edges = [(X_MIN, cuts[0] - 1.0), (cuts[0] + 1.0, cuts[1] - 1.0), (cuts[1] + 1.0, X_MAX)]
        for x0, x1 in edges:
            x1 = max(x1, x0 + 2.0)
            lines.append(_curve(rng, float(y), x0, x1))
    return lines


def _crossings(rng: np.random.Generator) -> list[np.ndarray]:
    """PER_CLASS closed rectangles about 3 m x 8-14 m, at random poses."""
    rings = []
    for _ in range(PER_CLASS):
        centre = rng.uniform((X_MIN + 4, Y_MIN + 4), (X_MAX - 4, Y_MAX - 4))
        half = np.array([1.5, rng.uniform(4.0, 7.0)]) * np.array([1.0, 1.0])
        angle = rng.uniform(0, np.pi)
        corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1], [-1, -1]]) * half
        rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        rings.append(corners @ rotation.T + centre)
    return rings


def make_frame(rng: np.random.Generator) -> tuple[tuple, tuple]:
    """One synthetic frame: (GT classes, polylines), (pred classes, scores, polylines)."""
    dividers = _longitudinal(rng, rng.uniform(-6.0, 6.0) + np.array([-3.5, 0.0, 3.5]))
    boundaries = _longitudinal(rng, np.array([rng.uniform(-14, -9), rng.uniform(9, 14), 0.0]))
    boundaries[6:] = [line[:, ::-1] * (1.0, 0.5) for line in boundaries[6:]]  # lateral pieces
    gt_lines = dividers + _crossings(rng) + boundaries
    gt_classes = np.repeat(np.arange(3), PER_CLASS)

    pred_lines, pred_classes, pred_scores = [], [], []
    twenty = resample_polylines(gt_lines, 20)
    for index in rng.permutation(len(gt_lines)):
        if len(pred_lines) >= PER_FRAME or rng.random() > 0.85:
            continue
        noise = rng.normal(0.0, rng.uniform(0.1, 0.6), 2) + rng.normal(0.0, 0.15, (20, 2))
        pred_lines.append(twenty[index] + noise)
        wrong = rng.random() < 0.1
        pred_classes.append(int(rng.integers(3)) if wrong else int(gt_classes[index]))
        pred_scores.append(rng.uniform(0.3, 1.0))
        if rng.random() < 0.15 and len(pred_lines) < PER_FRAME:  # a duplicate, lower score
            pred_lines.append(pred_lines[-1] + rng.normal(0.0, 0.2, (20, 2)))
            pred_classes.append(pred_classes[-1])
            pred_scores.append(pred_scores[-1] * rng.uniform(0.3, 0.9))
    while len(pred_lines) < PER_FRAME:
        start = rng.uniform((X_MIN, Y_MIN), (X_MAX, Y_MAX))
        step = rng.normal(0.0, 1.0, 2)
        step *= rng.uniform(5.0, 30.0) / np.linalg.norm(step) / 19
        pred_lines.append(start + np.arange(20)[:, None] * step + rng.normal(0, 0.1, (20, 2)))
        pred_classes.append(int(rng.integers(3)))
        pred_scores.append(rng.uniform(0.0, 0.5))
    pred = (np.array(pred_classes), np.array(pred_scores, np.float32), pred_lines)
    return (gt_classes, gt_lines), pred


def make_job(num_frames: int, seed: int = 0, dims: int = 2) -> tuple[dict, dict]:
    rng = np.random.default_rng(seed)
    gt, pred = {}, {}
    for index in range(num_frames):
        sample_id = f"frame-{index:05d}"
        gt[sample_id], pred[sample_id] = make_frame(rng)
    if dims == 3:  # heights from their own stream: the 2D job stays the same
        heights = np.random.default_rng(seed + 1)
        for sample_id in gt:
            ground = heights.normal(0.0, (1.0, 0.02, 0.02))  # a tilted plane per frame
            classes, lines = gt[sample_id]
            gt[sample_id] = (classes, [_lift(line, ground, heights, 0.0) for line in lines])
            classes, scores, lines = pred[sample_id]
            lifted = [_lift(line, ground, heights, 0.6) for line in lines]
            pred[sample_id] = (classes, scores, lifted)
    return gt, pred


def _lift(
    line: np.ndarray, ground: np.ndarray, rng: np.random.Generator, error: float
) -> np.ndarray:
    """The line with z on the frame's ground plane, offset by up to +-`error` metres."""
    z = ground[0] + line @ ground[1:] + rng.uniform(-error, error)
    return np.column_stack([line, z])


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, QUICK_ARGS)
    parser.add_argument("--frames", type=int, default=6019)
    parser.add_argument("--reference-frames", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--markdown", action="store_true", help="print a Markdown table")
    parser.add_argument("--dims", type=int, choices=(2, 3), default=2, help="2D or 3D scoring")
    parser.add_argument("--protocol", choices=PROTOCOLS, default="maptr", help="scoring protocol")
    args = parse_args(parser, argv, QUICK_ARGS)
    if args.protocol == "streammapnet" and args.dims == 3:
        parser.error("--protocol streammapnet scores in 2D here (its reference is 2D)")
    scoring = load_protocol(args.protocol).scoring((X_MIN, Y_MIN, X_MAX, Y_MAX))

    def reference_of(sub_gt: dict, sub_pred: dict) -> dict:
        if args.protocol == "streammapnet":
            return reference_evaluate_streammapnet(sub_gt, sub_pred, (X_MAX - X_MIN, Y_MAX - Y_MIN))
        return reference_evaluate(sub_gt, sub_pred, code_size=args.dims)

    gt, pred = make_job(args.frames, dims=args.dims)
    num_pred = sum(len(p[0]) for p in pred.values())
    num_gt = sum(len(g[0]) for g in gt.values())
    full = medians(
        lambda: evaluate(gt, pred, workers=args.workers, dims=args.dims, scoring=scoring),
        args.repeats,
    )
    wall, cpu, fast = full.wall, full.cpu, full.result

    subset = sorted(gt)[: args.reference_frames]
    sub_gt = {sid: gt[sid] for sid in subset}
    sub_pred = {sid: pred[sid] for sid in subset}
    ref = medians(lambda: reference_of(sub_gt, sub_pred), 1)
    ref_wall, ref_cpu, reference = ref.wall, ref.cpu, ref.result
    sub = medians(lambda: evaluate(sub_gt, sub_pred, dims=args.dims, scoring=scoring), args.repeats)
    sub_cpu, sub_fast = sub.cpu, sub.result
    per_frame = ref_cpu / len(subset)
    worst = max(
        abs(sub_fast.ap[c][t] - reference["ap"][c][repr(t)])
        for c in sub_fast.ap
        for t in sub_fast.ap[c]
    )
    rows = [
        ("fast path", f"{args.frames} (workers={args.workers})", wall, cpu, cpu / args.frames),
        ("reference", f"first {len(subset)}", ref_wall, ref_cpu, per_frame),
    ]
    notes = [
        f"job: {args.frames} frames ({args.dims}D, protocol {args.protocol}), {num_gt} GT, "
        f"{num_pred} predictions; fast path: medians of {args.repeats}; {fast.summary()}",
        f"reference extrapolated to {args.frames} frames: {per_frame * args.frames:.0f} s CPU",
        f"speed-up, CPU per frame: {per_frame / (cpu / args.frames):.0f}x over the full job, "
        f"{ref_cpu / sub_cpu:.0f}x on the same {len(subset)} frames",
        f"same {len(subset)} frames: max |AP fast - AP reference| = {worst:.2e}",
    ]
    if args.markdown:
        print("| evaluator | frames | wall s | CPU s | CPU ms/frame |")
        print("|---|---|---:|---:|---:|")
        for name, frames, w, c, f in rows:
            print(f"| {name} | {frames} | {w:.2f} | {c:.2f} | {f * 1e3:.2f} |")
        print()
        print("\n".join(f"- {note}" for note in notes))
    else:
        for name, frames, w, c, f in rows:
            print(f"{name}: {frames} frames, wall {w:.2f} s, CPU {c:.2f} s, {f * 1e3:.2f} ms/frame")
        print("\n".join(notes))
    return 0


if __name__ == "__main__":
    run(main)
