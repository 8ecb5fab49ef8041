"""Options of ``swarmtrack rig import|sync``, ``swarmtrack detections import`` and
``swarmtrack tracks export`` (the interop commands; run by :mod:`swarmtrack.cli.rig` and
:mod:`swarmtrack.cli.interop`)."""

from __future__ import annotations

import argparse
from pathlib import Path


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _vector3(text: str) -> tuple[float, float, float]:
    values = _floats(text)
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z, got {text!r}")
    return values[0], values[1], values[2]


def _names(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(","))
    if any(not n for n in names):
        raise argparse.ArgumentTypeError(f"expected comma-separated camera names, got {text!r}")
    return names


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, e.g. 1920x1080, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"image size must be positive, got {text!r}")
    return w, h


def _named_file(text: str) -> tuple[str, Path]:
    name, sep, path = text.partition("=")
    if not sep or not name or not path:
        raise argparse.ArgumentTypeError(f"expected CAMERA=PATH, got {text!r}")
    return name, Path(path)


def add_interop_commands(sub: argparse._SubParsersAction) -> None:
    """Add the ``rig``, ``detections`` and ``tracks`` commands to the top-level subparsers."""
    _add_rig(sub)
    _add_detections(sub)
    _add_tracks(sub)


def _add_rig(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("rig", help="import a calibration into rig.json; measure camera clock offsets")
    rig_sub = p.add_subparsers(title="rig commands", metavar="RIG_COMMAND", dest="rig_command", required=True)
    q = rig_sub.add_parser(
        "import",
        help="OpenCV FileStorage YAML/XML, Kalibr camchain.yaml or COLMAP cameras.txt + images.txt to rig.json",
        description="Convert a calibration to rig.json (z-up world, metres) and print what the rig can measure.",
    )
    q.add_argument("files", type=Path, nargs="+", metavar="FILE", help="calibration file(s)")
    q.add_argument("--out", type=Path, required=True, help="rig.json to write")
    q.add_argument(
        "--world",
        choices=("first-camera", "ground"),
        default="first-camera",
        help="first-camera: origin at the first camera, y its optical axis, z its image up (a level camera); "
        "ground: z along --up, origin --height below the first camera (default first-camera)",
    )
    g = q.add_mutually_exclusive_group()
    g.add_argument("--up", type=_vector3, metavar="X,Y,Z", help="up direction in the first camera's frame (ground)")
    g.add_argument(
        "--gravity", type=_vector3, metavar="X,Y,Z", help="gravity (pointing down) in the first camera's frame (ground)"
    )
    q.add_argument("--height", type=float, default=0.0, help="first camera's height above the ground, m (ground)")
    q.add_argument("--scale", type=float, default=1.0, help="factor on every translation (e.g. 0.001 for mm)")
    q.add_argument("--names", type=_names, metavar="A,B,...", help="camera names, in the file's order")
    q.add_argument("--image-size", type=_size, metavar="WxH", help="image size for cameras whose file has none")
    q.add_argument("--fps", type=_floats, metavar="F[,F...]", help="frame rate, one for all or one per camera")
    q.add_argument(
        "--model", choices=("opencv", "fisheye"), help="lens model of an OpenCV file whose D does not say (4 numbers)"
    )
    q.set_defaults(command="rig")

    q = rig_sub.add_parser(
        "sync",
        help="estimate each camera's clock offset from a flight's detections; writes time_offset_s",
        description="Estimate camera clock offsets (and optionally rates) by maximising the multi-view "
        "consistency of the detections; writes rig.json with time_offset_s.",
    )
    q.add_argument("--rig", type=Path, required=True, help="rig.json")
    q.add_argument("--detections", type=Path, required=True, help="detections.csv of a flight")
    q.add_argument("--out", type=Path, required=True, help="rig.json to write, with time_offset_s")
    q.add_argument("--reference", help="camera whose clock is the common clock (default: the first)")
    q.add_argument("--max-offset", type=float, default=1.0, help="search offsets within +-this many seconds (1)")
    q.add_argument("--rate", action="store_true", help="also estimate each clock's rate (reported, ppm)")
    q.add_argument("--json", type=Path, help="write the estimates and their quality here")
    q.add_argument(
        "--detections-out",
        type=Path,
        help="also write the detections re-framed on the common clock (frames of a file recorded on "
        "unsynchronised clocks are not one instant; the tracker needs them to be)",
    )
    q.set_defaults(command="rig")


def _add_detections(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("detections", help="import detections of other tools into detections.csv")
    d_sub = p.add_subparsers(title="detections commands", metavar="DET_COMMAND", dest="det_command", required=True)
    q = d_sub.add_parser(
        "import",
        help="MOT det.txt per camera, YOLO txt folders, or a CSV with a column map, to detections.csv",
        description="Convert per-camera detections to detections.csv (formats.md). Times come from --fps "
        "(frame / fps) or a time column; frames are the rig's common frame stream.",
    )
    q.add_argument("--format", choices=("mot", "yolo", "csv"), required=True)
    q.add_argument("--rig", type=Path, required=True, help="rig.json (camera names, image sizes, fps)")
    q.add_argument(
        "--input",
        type=_named_file,
        action="append",
        required=True,
        metavar="CAMERA=PATH",
        help="one per camera: a det.txt (mot), a folder of .txt (yolo), or a CSV (csv; CAMERA=* when it has a camera column)",
    )
    q.add_argument("--out", type=Path, required=True, help="detections.csv to write")
    q.add_argument("--fps", type=float, help="frame rate of the inputs (default: the rig camera's fps)")
    q.add_argument("--first-frame", type=int, default=None, help="frame number of the first frame (mot 1, yolo 0)")
    q.add_argument(
        "--columns",
        help="csv: column map, e.g. frame=frame_id,cx=x,cy=y,w=width,h=height,score=conf,camera=cam,time=t",
    )
    q.add_argument("--corner", action="store_true", help="csv: x, y give the top-left corner, not the centre")
    q.add_argument("--min-score", type=float, default=0.0, help="drop detections scored below this")
    q.set_defaults(command="detections")


def _add_tracks(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("tracks", help="export tracks.csv to other tools' formats")
    t_sub = p.add_subparsers(title="tracks commands", metavar="TRACKS_COMMAND", dest="tracks_command", required=True)
    q = t_sub.add_parser(
        "export",
        help="tracks.csv to the MOT challenge layout: 3D, or 2D per camera through the rig",
        description="Write MOT-challenge text files: 3D (frame,id,-1,-1,-1,-1,1,x,y,z) or, with --rig, "
        "one 2D file per camera (frame,id,left,top,width,height,1,-1,-1,-1) of the projected tracks.",
    )
    q.add_argument("--tracks", type=Path, required=True)
    q.add_argument("--format", choices=("mot",), default="mot")
    q.add_argument("--out", type=Path, required=True, help="3D: the file; 2D (--rig): a folder, one <camera>.txt each")
    q.add_argument("--rig", type=Path, help="project into each camera (2D boxes) instead of 3D rows")
    q.add_argument("--size", type=float, default=0.5, help="2D: drone size for the projected box, m (0.5)")
    q.add_argument("--first-frame", type=int, default=1, help="MOT frame number of tracks.csv frame 0 (1)")
    q.set_defaults(command="tracks")
