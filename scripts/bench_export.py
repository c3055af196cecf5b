"""Benchmark: export_maptr (cache -> MapTR info pickle) against a per-sample reference, same run.

Builds a nuScenes-like (6 cameras, 2D) and an AV2-like (7 ring cameras, 3D) cache of synthetic
samples (mapdata.synthetic.cache_samples: 10 dividers, 2 crossings, 8 boundaries of ~30
vertices per sample, replicated under new ids to reach --frames) with every export field, then
times, on one core: the export (columnar read, vectorised poses, dict building, pickling) and
a per-sample reference that decodes each MapSample and builds its dict with per-camera matrix
algebra, the way a converter loop would. Both write the same annotation; the reference is
checked to give the same pickle content on the first samples. The export reads a dataset
root written for the caches: every image and lidar file (empty), and for nuScenes the tables
its sweeps need (a key-frame LIDAR_TOP per sample, 9 sweeps between key frames, 20 Hz) and a
CAN bus expansion (50 Hz pose messages); the reference builds the cameras and the annotation
only.

    PYTHONPATH=. python scripts/bench_export.py [--frames 6019] [--repeats 3] [--quick]
"""

from __future__ import annotations

import json
import os
import pickle
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from benchlib import bench_parser, medians, parse_args, run
from scipy.spatial.transform import Rotation

from mapdata.cache import CacheWriter, MapCache
from mapdata.compat.maptr_export import export_maptr
from mapdata.compat.maptr_export_av2 import AV2_CAMERAS
from mapdata.compat.maptr_export_nuscenes import NUSCENES_CAMERAS
from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.types import GTConfig, MapSample

QUICK_ARGS = ("--frames", "600", "--repeats", "3")
REPORT_ARGS = ("--markdown",)
UNIQUE = 60  # distinct synthetic samples, replicated under new ids
PER_SCENE = 40


def _export_ready(samples: list[MapSample], dataset: str, frames: int) -> list[MapSample]:
    """`frames` samples of scenes of PER_SCENE, with the baseline's cameras and every
    export field (camera poses = the sample pose shifted, as a moving car's)."""
    names = NUSCENES_CAMERAS if dataset == "nuscenes" else AV2_CAMERAS
    out = []
    for k in range(frames):
        base = samples[k % len(samples)]
        scene, frame = divmod(k, PER_SCENE)
        scene_id = f"scene-{scene:05d}"
        stamp = 1_600_000_000_000_000_000 + scene * 10**12 + frame * 100_000_000
        sample_id = f"{scene_id}-{frame:03d}" if dataset == "nuscenes" else f"{scene_id}/{stamp}"
        cameras = []
        for j, name in enumerate(names):
            pose = base.ego2global.copy()
            pose[0, 3] += 0.01 * j
            camera = base.cameras[j]
            cameras.append(replace(camera, name=name, ego2global=pose, token=f"{sample_id}-{j}"))
        last = frame == PER_SCENE - 1 or k == frames - 1
        out.append(
            replace(
                base,
                sample_id=sample_id,
                dataset=dataset,
                scene_id=scene_id,
                timestamp_ns=stamp,
                cameras=cameras,
                lidar2ego=np.eye(4),
                lidar_path=f"samples/LIDAR_TOP/{sample_id}.bin",
                prev_sample_id="" if frame == 0 else out[-1].sample_id,
                next_sample_id="" if last else f"next-of-{sample_id}",
            )
        )
    return out


def _write_cache(out: Path, dataset: str, frames: int) -> tuple[Path, list[MapSample]]:
    config = GTConfig(origin="lidar" if dataset == "nuscenes" else "ego")
    base = synthetic_samples(UNIQUE, config, seed=3, with_mask=False)
    options = {"version": "v1.0-trainval"} if dataset == "nuscenes" else {"frames": "sensor"}
    samples = _export_ready(base, dataset, frames)
    with CacheWriter(out, config, dataset, "val", source_options=options) as writer:
        for sample in samples:
            writer.add(sample)
    return out, samples


def _nuscenes_tables(samples: list[MapSample]) -> dict[str, list[dict[str, Any]]]:
    """The tables the export's sweeps read: one key-frame LIDAR_TOP per sample, 9 sweeps
    between consecutive key frames of a scene (poses: the key frame's, shifted)."""
    tables: dict[str, list[dict[str, Any]]] = {
        "sensor": [{"token": "lidar", "channel": "LIDAR_TOP", "modality": "lidar"}],
        "calibrated_sensor": [
            {
                "token": "lidar-cal",
                "sensor_token": "lidar",
                "translation": [0.0, 0.0, 0.0],
                "rotation": [1.0, 0.0, 0.0, 0.0],
                "camera_intrinsic": [],
            }
        ],
        "scene": [],
        "sample": [],
        "sample_data": [],
        "ego_pose": [],
    }
    previous: dict[str, Any] | None = None
    for sample in samples:
        if not tables["scene"] or tables["scene"][-1]["token"] != sample.scene_id:
            name = f"scene-{len(tables['scene']):04d}"
            tables["scene"].append({"token": sample.scene_id, "name": name})
            previous = None
        stamp = sample.timestamp_ns // 1000
        tables["sample"].append(
            {"token": sample.sample_id, "scene_token": sample.scene_id, "timestamp": stamp}
        )
        steps = range(9, -1, -1) if previous is not None else range(0, -1, -1)
        for j in steps:  # the sweeps before this key frame, then the key frame (j = 0)
            token = f"{sample.sample_id}-lidar-{j}"
            tables["ego_pose"].append(
                {"token": token, "timestamp": stamp - 50_000 * j,
                 "translation": (sample.ego2global[:3, 3] - [0.4 * j, 0.0, 0.0]).tolist(),
                 "rotation": _quaternion(sample.ego2global)}
            )  # fmt: skip
            record = {
                "token": token, "sample_token": sample.sample_id, "ego_pose_token": token,
                "calibrated_sensor_token": "lidar-cal", "timestamp": stamp - 50_000 * j,
                "is_key_frame": j == 0, "filename": f"sweeps/LIDAR_TOP/{token}.bin",
                "prev": previous["token"] if previous is not None else "", "next": "",
            }  # fmt: skip
            if j == 0:
                record["filename"] = sample.lidar_path
            if previous is not None:
                previous["next"] = token
            tables["sample_data"].append(record)
            previous = record
    return tables


def _can_bus(samples: list[MapSample], scenes: list[dict[str, Any]]) -> dict[str, list[dict]]:
    """Per scene name, 50 Hz pose messages over the scene's samples."""
    names = {scene["token"]: scene["name"] for scene in scenes}
    spans: dict[str, list[int]] = {}
    for sample in samples:
        spans.setdefault(names[sample.scene_id], []).append(sample.timestamp_ns // 1000)
    return {
        name: [
            {
                "accel": [0.1, 0.0, 0.0],
                "orientation": [1.0, 0.0, 0.0, 0.0],
                "pos": [0.01 * k, 0.0, 0.0],
                "rotation_rate": [0.0, 0.0, 0.01],
                "utime": utime,
                "vel": [5.0, 0.0, 0.0],
            }
            for k, utime in enumerate(range(min(stamps) - 20_000, max(stamps) + 20_000, 20_000))
        ]
        for name, stamps in spans.items()
    }


def _write_root(root: Path, samples: list[MapSample], dataset: str) -> None:
    """The dataset root the export checks and reads (empty sensor files, nuScenes tables)."""
    paths = {s.lidar_path for s in samples} | {c.path for s in samples for c in s.cameras}
    for path in sorted(p for p in paths if p is not None):
        (root / path).parent.mkdir(parents=True, exist_ok=True)
        (root / path).touch()
    if dataset != "nuscenes":
        return
    tables = _nuscenes_tables(samples)
    (root / "v1.0-trainval").mkdir(parents=True)
    for name, records in tables.items():
        (root / "v1.0-trainval" / f"{name}.json").write_text(json.dumps(records))
    (root / "can_bus").mkdir()
    for name, messages in _can_bus(samples, tables["scene"]).items():
        (root / "can_bus" / f"{name}_pose.json").write_text(json.dumps(messages))


def _quaternion(matrix: np.ndarray) -> list[float]:
    q = Rotation.from_matrix(matrix[:3, :3]).as_quat(scalar_first=True)
    return (q if q[0] >= 0 else -q).tolist()


def _reference_info(sample: MapSample, dataset: str, root: str) -> dict[str, Any]:
    """One sample's record built from its MapSample alone, per camera (the reference)."""
    order = np.argsort(sample.instance_class, kind="stable")
    annotation: dict[str, list[np.ndarray]] = {
        n: [] for n in ("divider", "ped_crossing", "boundary")
    }
    for row in order:
        v = sample.instance_polyline[row].astype(np.float64)
        name = ("divider", "ped_crossing", "boundary")[sample.instance_class[row]]
        annotation[name].append(np.stack([-v[:, 1], v[:, 0]], 1) if dataset == "nuscenes" else v)
    cams = {}
    for camera in sample.cameras:
        if dataset == "nuscenes":
            lidar_from_global = np.linalg.inv(sample.ego2global @ sample.lidar2ego)
            s2l = lidar_from_global @ camera.ego2global @ camera.cam2ego
            cams[camera.name] = {
                "data_path": os.path.join(root, camera.path),
                "type": camera.name,
                "sample_data_token": camera.token,
                "sensor2ego_translation": camera.cam2ego[:3, 3].tolist(),
                "sensor2ego_rotation": _quaternion(camera.cam2ego),
                "ego2global_translation": camera.ego2global[:3, 3].tolist(),
                "ego2global_rotation": _quaternion(camera.ego2global),
                "timestamp": camera.timestamp_ns // 1000,
                "sensor2lidar_rotation": s2l[:3, :3],
                "sensor2lidar_translation": s2l[:3, 3],
                "cam_intrinsic": camera.intrinsics,
            }
        else:
            cams[camera.name] = {
                "img_fpath": os.path.join(root, camera.path),
                "intrinsics": camera.intrinsics,
                "extrinsics": np.linalg.inv(camera.cam2ego),
                "e2g_translation": camera.ego2global[:3, 3],
                "e2g_rotation": camera.ego2global[:3, :3],
            }
    return {"token": sample.sample_id, "cams": cams, "annotation": annotation}


def _reference_export(cache_dir: Path, dataset: str, out: Path) -> list[dict[str, Any]]:
    records = [_reference_info(s, dataset, "data") for s in MapCache(cache_dir)]
    with open(out, "wb") as f:
        pickle.dump(records, f, protocol=4)
    return records


def _same_annotations(ours: dict[str, Any], reference: list[dict[str, Any]], dataset: str) -> bool:
    key = "infos" if dataset == "nuscenes" else "samples"
    by_id = {r["token"]: r for r in reference}
    for record in ours[key][:50]:
        sample_id = (
            record["token"] if dataset == "nuscenes" else record["token"].replace("_", "/", 1)
        )
        theirs = by_id[sample_id]["annotation"]
        for name, lines in record["annotation"].items():
            if len(lines) != len(theirs[name]):
                return False
            if not all(np.array_equal(a, b) for a, b in zip(lines, theirs[name], strict=True)):
                return False
    return True


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, QUICK_ARGS)
    parser.add_argument(
        "--frames", type=int, default=6019, help="samples per cache (default: 6019)"
    )
    parser.add_argument("--repeats", type=int, default=3, help="timed runs (default: 3)")
    parser.add_argument("--markdown", action="store_true", help="print a Markdown table")
    args = parse_args(parser, argv, QUICK_ARGS)
    rows, notes = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for dataset in ("nuscenes", "av2"):
            cache, samples = _write_cache(Path(tmp) / dataset, dataset, args.frames)
            root = str(Path(tmp) / f"{dataset}-root")
            _write_root(Path(root), samples, dataset)
            out = Path(tmp) / f"{dataset}.pkl"
            fast = medians(lambda: export_maptr(cache, root, out), args.repeats)  # noqa: B023
            with open(out, "rb") as f:
                ours = pickle.load(f)
            ref_out = Path(tmp) / f"{dataset}-ref.pkl"
            ref = medians(lambda: _reference_export(cache, dataset, ref_out), args.repeats)  # noqa: B023
            same = _same_annotations(ours, ref.result, dataset)
            size = out.stat().st_size / 2**20
            for name, timing in (("export_maptr", fast), ("per-sample reference", ref)):
                rows.append((dataset, name, timing.wall, timing.cpu, args.frames / timing.cpu))
            notes.append(
                f"{dataset}: pickle {size:.1f} MiB; speed-up (CPU) {ref.cpu / fast.cpu:.1f}x; "
                f"annotations equal on the first 50 samples: {same}; export CPU s per run "
                + ", ".join(f"{c:.2f}" for c in fast.cpus)
            )
    notes.append(
        f"{args.frames} samples per cache, medians of {args.repeats} runs, one process "
        "(the export is single-threaded); samples/s = samples / median CPU s"
    )
    if args.markdown:
        print("| dataset | exporter | wall s | CPU s | samples/s (CPU) |")
        print("|---|---|---:|---:|---:|")
        for dataset, name, w, c, rate in rows:
            print(f"| {dataset} | {name} | {w:.2f} | {c:.2f} | {rate:.0f} |")
        print()
        print("\n".join(f"- {note}" for note in notes))
    else:
        for dataset, name, w, c, rate in rows:
            print(f"{dataset} {name}: wall {w:.2f} s, CPU {c:.2f} s, {rate:.0f} samples/s")
        print("\n".join(notes))
    return 0


if __name__ == "__main__":
    run(main)
