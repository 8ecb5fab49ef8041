"""README's detector table, from ``benchmarks/bench_detect.py --json`` (benchmarks/results/detect.json).

The same table goes into docs/model_card.md, so the two never quote different figures. Targets
are issue 14's (the stricter successors of issue 4's).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from figures_tables import Row, num

SOURCE = "benchmarks/results/detect.json"
MAP50_TARGET = 0.90
BOXES_TARGET = 0.95  # recall and precision
MOTA_TARGET = 0.95
SPEED_TARGET_MS = 50.0


def rows(doc: dict[str, Any]) -> Iterator[Row]:
    """Every row of the detector table whose section the run included."""
    if "drone_net" in doc:
        d = doc["drone_net"]
        s = d["scores"]
        yield Row(
            f"drone-net test split ({d['images']} photos, `--imgsz {d['imgsz']}`), shipped model: mAP@0.5"
            "; centre-hit AP; recall / precision at 0.25",
            f"mAP@0.5 ≥ {MAP50_TARGET:.2f}",
            f"{d['map50']:.3f}; {num(s['centre_ap'], '.3f')}; {num(s['recall'], '.3f')} / {num(s['precision'], '.3f')}",
            d["map50"] >= MAP50_TARGET,
        )
    if "rendered" in doc:
        r = doc["rendered"]
        b, t = r["boxes"], r["tracks"]
        trees = {"off": "no tree lines", "on": "tree lines", "auto": "tree lines in some views"}[r["trees"]]
        flight = f"rendered `swarm-50` seed {r['seed']}, {r['duration_s']:g} s, {r['images']} 1920×1080 images, {trees}"
        yield Row(
            f"{flight}, `--imgsz {r['imgsz']}`: boxes of drones ≥ {b['min_side_px']} px (hit: IoU ≥ {b['iou']:g})",
            f"recall ≥ {BOXES_TARGET:.2f}, precision ≥ {BOXES_TARGET:.2f}",
            f"{b['recall']:.3f} / {b['precision']:.3f} ({b['tp']} hits, {b['fp']} false alarms, {b['fn']} misses)",
            b["recall"] >= BOXES_TARGET and b["precision"] >= BOXES_TARGET,
        )
        yield Row(
            f"images → detector → tracks on that flight (tracker pixel noise {r['tracker_pixel_sigma_px']:g} px):"
            " MOTA; IDF1, ID switches, RMSE",
            f"MOTA ≥ {MOTA_TARGET:.2f}",
            f"{t['mota']:.3f}; {t['idf1']:.3f}, {t['num_switches']}, {t['position_rmse_m']:.3f} m",
            t["mota"] >= MOTA_TARGET,
        )
    if "lookalikes" in doc:
        la = doc["lookalikes"]
        fired = ", ".join(f"{k}s {v['fired']} / {v['shown']}" for k, v in la["fired"].items())
        yield Row(
            f"drone-free rendered skies, 8 birds / planes / helicopters of 10–60 px each ({la['frames']} frames):"
            " false detections per frame at 0.25",
            "",
            f"{la['false_per_frame']:.2f} ({fired} fire)",
        )
    if "speed" in doc:
        sp = doc["speed"]
        med = sp["median_ms"]
        plain = med.get("one 640 px pass")
        full = med.get("full resolution")
        yield Row(
            f"detector, 1080p JPEG sequence of 20 movers, {sp['threads']} threads, decode to NMS: default (`--imgsz"
            f" auto`, motion cue) / one 640 px pass / full resolution, same run",
            f"default ≤ {SPEED_TARGET_MS:g} ms",
            f"{sp['default_ms']:.1f} / {num(plain, '.1f')} / {num(full, '.1f')} ms"
            + (
                f" ({sp['default_ms'] / plain:.2f} × / 1 / {full / plain:.2f} × the 640 px pass)"
                if plain and full
                else ""
            )
            + f", load average {sp['load_average_1min']:.1f}",
            sp["default_ms"] <= SPEED_TARGET_MS,
        )
    if "letterbox" in doc:
        lb = doc["letterbox"]
        yield Row(
            "letterbox round trip",
            f"≤ {lb['target_px']:g} px",
            f"{lb['max_error_px']:.0e} px",
            lb["max_error_px"] <= lb["target_px"],
        )
