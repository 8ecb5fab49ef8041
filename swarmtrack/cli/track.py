"""``swarmtrack track``: detections or video into tracks.csv, with Rerun, streams and ``--smooth``."""

from __future__ import annotations

import argparse
import sys

from geometry.errors import InputError
from swarmtrack.cli.common import (
    detected_frames,
    make_detector,
    open_sinks,
    open_video,
    progress_enabled,
    tracker_config,
    warn,
)
from swarmtrack.cli.options_cuas import open_cuas_streams, paced_frames
from swarmtrack.cli.parser import DETECTOR_PIXEL_SIGMA


def run(args: argparse.Namespace) -> int:
    from geometry.rig import degenerate_rig_warnings, load_rig
    from swarmtrack.io import TracksWriter, check_writable, read_detections
    from swarmtrack.pipeline import Progress, track_frames
    from swarmtrack.pipeline.consistency import NoiseConsistency

    if args.smooth and args.motion == "imm":
        warn("--smooth uses a constant-velocity RTS smoother; with --motion imm it is an approximation")
    if args.pixel_sigma is None and (args.video or args.images):
        args.pixel_sigma = DETECTOR_PIXEL_SIGMA
    config = tracker_config(args)
    rig = load_rig(args.rig)
    for line in degenerate_rig_warnings(rig):
        warn(f"{args.rig}: {line}")
    check_writable(args.out)
    if (args.detections is None) == (not args.video and not args.images):
        raise InputError("track: give either --detections FILE or --video/--images sources")
    if args.assets is not None and not args.stream:
        raise InputError("--assets: only streams use it; add --stream SPEC")
    sinks = open_sinks(args, rig)  # fails on a bad --rrd before any tracking
    try:
        sinks += open_cuas_streams(args, rig, config)
        if args.detections is not None:
            detections = read_detections(args.detections, rig, warn=warn)
            n_frames = int(detections.frame_numbers.size)
            frames = detections.frames(rig, fill_gaps=True)
        else:
            frames, n_frames = _video_frames(args, rig, sinks)
        collector = None
        if args.smooth:
            from swarmtrack.analysis.smoothing import SmoothingCollector

            collector = SmoothingCollector()
        progress = Progress(n_frames, enabled=progress_enabled(args.progress, n_frames))
        settle_s = config.pixel_noise_memory_s if config.pixel_noise == "auto" else 0.0
        consistency = NoiseConsistency(rig.names, settle_s=settle_s)
        with TracksWriter(args.out, with_covariance=not args.no_covariance, origin=_geodetic(args, rig)) as writer:
            stats = track_frames(
                rig,
                paced_frames(args, frames),
                config=config,
                writer=writer,
                sinks=sinks,
                progress=progress,
                observers=[consistency, collector] if collector else [consistency],
            )
    finally:
        for sink in sinks:
            sink.close()
    out = sys.stderr if any(spec.endswith(":-") for spec in args.stream) else sys.stdout
    if collector is not None:
        from swarmtrack.analysis.smoothing import smoothed_tracks, write_smoothed_tracks

        rows = write_smoothed_tracks(
            args.out,
            smoothed_tracks(collector, accel_std_mps2=config.accel_std_mps2),
            with_covariance=not args.no_covariance,
            origin=_geodetic(args, rig),  # the causal file's lat/lon/alt columns, of the smoothed positions
        )
        print(f"smoothed {rows} rows (Rauch-Tung-Striebel) -> {args.out}", file=out)
    print(
        f"tracked {stats.frames} frames in {stats.total_secs:.2f} s (tracker {stats.tracker_fps:.0f} frames/s): "
        f"{stats.track_ids} tracks, {stats.rows_written} rows -> {args.out}",
        file=out,
    )
    if args.rrd:
        print(f"recording: {args.rrd}  (open with: rerun {args.rrd})", file=out)
    _report_consistency(consistency, stats, config, out)
    if args.serve:
        _keep_serving(sinks, out)
    return 0


def _geodetic(args: argparse.Namespace, rig):
    """The world origin for tracks.csv's lat/lon/alt columns: --origin, else the rig's, else None."""
    from swarmtrack.geodesy import GeodeticOrigin, parse_origin

    if args.origin is not None:
        return parse_origin(args.origin)
    return GeodeticOrigin(*rig.origin_wgs84) if rig.origin_wgs84 is not None else None


def _report_consistency(consistency, stats, config, out) -> None:
    """The end-of-run noise check: one line per run, a warning per camera whose innovations
    do not fit the noise the tracker assumed (``swarmtrack.pipeline.consistency``)."""
    from swarmtrack.pipeline.consistency import consistency_lines

    summary, warnings = consistency_lines(
        consistency.figures(), sigma_px=stats.pixel_sigma_px, estimated=config.pixel_noise == "auto"
    )
    print(summary, file=out)
    for line in warnings:
        warn(line)


def _keep_serving(sinks, out) -> None:
    """--serve: the viewer server lives in this process; keep it up until Ctrl-C."""
    import time

    urls = [str(url) for s in sinks if (url := getattr(s, "url", None))]
    print(f"serving the recording at {', '.join(urls) or 'the Rerun server'}; press Ctrl-C to stop", file=out)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        print("stopped serving", file=out)


def _video_frames(args: argparse.Namespace, rig, sinks):
    reader = open_video(args, rig)
    detector = make_detector(args)

    return detected_frames(rig, reader, detector, sinks), reader.frame_count
