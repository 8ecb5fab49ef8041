"""``swarmtrack detections import`` (MOT det.txt, YOLO txt folders, a mapped CSV to
detections.csv) and ``swarmtrack tracks export --format mot`` (3D, or 2D per camera)."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from geometry.errors import InputError


def run(args: argparse.Namespace) -> int:
    if args.command == "detections":
        return run_detections_import(args)
    return run_tracks_export(args)


def run_detections_import(args: argparse.Namespace) -> int:
    from geometry.rig import load_rig
    from swarmtrack.interop import detections_import as di
    from swarmtrack.io import check_writable, write_detections

    check_writable(args.out)
    rig = load_rig(args.rig)
    if args.fps is not None:
        if not args.fps > 0:
            raise InputError(f"--fps: must be positive, got {args.fps}")
        rig = replace(rig, cameras=tuple(replace(c, fps=args.fps) for c in rig.cameras))
    fps = {c.name: c.fps for c in rig.cameras}

    def rate(name: str) -> float:
        value = fps.get(name)
        if value is None:
            raise InputError(f"{args.rig}: camera {name!r} has no fps; give --fps")
        return value

    cameras: list[di.CameraRows] = []
    columns = di.parse_column_map(args.columns) if args.format == "csv" else {}
    for name, path in args.input:
        if args.format == "csv":
            cam = None if name == "*" else rig.camera(name).name
            rates = {n: rate(n) for n in fps} if "time" not in columns else {n: fps[n] or 1.0 for n in fps}
            cameras += di.read_mapped_csv(
                path, cam, columns, fps=rates, first_frame=args.first_frame or 0, corner=args.corner,
                min_score=args.min_score,
            )  # fmt: skip
            continue
        cam_obj = rig.camera(name)
        if args.format == "mot":
            first = 1 if args.first_frame is None else args.first_frame
            cameras.append(di.read_mot(path, name, fps=rate(name), first_frame=first, min_score=args.min_score))
        else:
            first = 0 if args.first_frame is None else args.first_frame
            cameras.append(
                di.read_yolo(
                    path, name, width=cam_obj.width, height=cam_obj.height, fps=rate(name), first_frame=first,
                    min_score=args.min_score,
                )
            )  # fmt: skip
    _check_unique(cameras)
    columns_out = di.detection_columns(rig, cameras)
    write_detections(args.out, columns_out, rig)
    counts = ", ".join(f"{c.camera} {c.time_s.size}" for c in cameras)
    print(f"wrote {args.out}: {columns_out['frame'].shape[0]} detections ({counts})")
    return 0


def _check_unique(cameras: list) -> None:
    seen = set()
    for rows in cameras:
        if rows.camera in seen:
            raise InputError(f"--input: camera {rows.camera!r} given twice")
        seen.add(rows.camera)


def run_tracks_export(args: argparse.Namespace) -> int:
    from geometry.rig import load_rig
    from swarmtrack.interop.mot_export import mot_2d_text, mot_3d_text
    from swarmtrack.io import atomic_write_text, check_writable, make_folder, read_tracks

    if not args.size > 0:
        raise InputError(f"--size: must be a positive number of metres, got {args.size}")
    tracks = read_tracks(args.tracks)
    if args.rig is None:
        check_writable(args.out)
        atomic_write_text(args.out, mot_3d_text(tracks, first_frame=args.first_frame))
        print(f"wrote {args.out}: {tracks['frame'].shape[0]} rows (MOT 3D)")
        return 0
    rig = load_rig(args.rig)
    folder = make_folder(args.out)
    for cam in rig.cameras:
        path = Path(folder) / f"{cam.name}.txt"
        text = mot_2d_text(tracks, cam, size_m=args.size, first_frame=args.first_frame)
        atomic_write_text(path, text)
        print(f"wrote {path}: {text.count(chr(10))} rows (MOT 2D)")
    return 0
