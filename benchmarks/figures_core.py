"""README's core-pipeline table, from ``benchmarks/bench_core.py --json`` (benchmarks/results/core.json).

Targets are those of issue 2 (written once, here, beside the test that decides them); a section
the run did not include (``--quick``, ``--only``) gives a row that says so instead of a figure.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from figures_tables import Row, each, num

SOURCE = "benchmarks/results/core.json"
# Issue 2's speed targets (frames/s, by drone count); the range targets travel in the JSON with each case.
SPEED_TARGETS = {10: 2000.0, 100: 1000.0, 1000: 60.0}
NEES_BAND = (2.0, 4.5)


def _not_run(case: str, target: str, section: str) -> Row:
    return Row(case, target, f"not measured: the run had no `{section}` section")


def _seeds(runs: list[dict[str, Any]]) -> str:
    return " / ".join(str(r["seed"]) for r in runs)


def range_rows(doc: dict[str, Any]) -> Iterator[Row]:
    if not doc.get("range"):
        yield _not_run("`seed-airsim` mean range error", "≤ 1 / 4 / 3 %", "range")
    for case in doc.get("range", []):
        lo, hi = case["band_m"]
        errs = case["range_error_pct"]
        per_seed = f" ({each(errs, '.2f')})" if len(errs) > 1 else ""
        target = case["target_pct"]
        yield Row(
            f"`seed-airsim` {lo:g}–{hi:g} m, σ = {case['pixel_sigma_px']:g} px, mean range error, default settings"
            f" (noise estimated), seeds {each(case['seeds'], 'd')}",
            f"≤ {target:g} %",
            f"{case['mean_range_error_pct']:.2f} %{per_seed}; raw triangulation {case['raw_triangulation_pct']:.1f} %,"
            f" one-frame Cramér–Rao {case['cramer_rao_pct']:.1f} %",
            case["mean_range_error_pct"] <= target,
        )


def fifty_rows(doc: dict[str, Any]) -> Iterator[Row]:
    runs = doc.get("fifty", [])
    target = "MOTA ≥ 0.99, IDF1 ≥ 0.98, ≤ 2 IDSW, RMSE ≤ 0.04 m"
    case = "`swarm-50` σ = 0.5 px (the 50-drone case), default settings"
    if not runs:
        yield _not_run(case, target, "fifty")
        return
    met = all(
        r["mota"] >= 0.99 and r["idf1"] >= 0.98 and r["id_switches"] <= 2 and r["position_rmse_m"] <= 0.04 for r in runs
    )
    yield Row(
        f"{case}, seeds {_seeds(runs)}",
        target,
        f"MOTA {each([r['mota'] for r in runs], '.3f')}; IDF1 {each([r['idf1'] for r in runs], '.3f')};"
        f" IDSW {each([r['id_switches'] for r in runs], 'd')}; RMSE {each([r['position_rmse_m'] for r in runs], '.3f')} m",
        met,
    )
    nees = [r["mean_nees_confirmed"] for r in runs]
    yield Row(
        "`swarm-50` σ = 0.5 px, mean NEES of confirmed tracks, default settings",
        f"{NEES_BAND[0]:g} – {NEES_BAND[1]:g}",
        each(nees, ".2f"),
        all(v is not None and NEES_BAND[0] <= v <= NEES_BAND[1] for v in nees),
    )


def identity_rows(doc: dict[str, Any]) -> Iterator[Row]:
    runs = doc.get("identity", [])
    if not runs:
        yield _not_run("`crossing`, `swarm-50` NEES, `lightshow-1000`", "", "identity")
        return
    crossing = [r for r in runs if r["scenario"] == "crossing"]
    if crossing:
        yield Row(
            f"`crossing`, default settings, seeds {_seeds(crossing)}: ID switches; MOTA",
            "0 ID switches, MOTA ≥ 0.97",
            f"{each([r['id_switches'] for r in crossing], 'd')}; {each([r['mota'] for r in crossing], '.3f')}",
            all(r["id_switches"] == 0 and r["mota"] >= 0.97 for r in crossing),
        )
    swarm = [r for r in runs if r["scenario"] == "swarm-50"]
    if swarm:
        sigma = swarm[0].get("pixel_sigma_px")
        nees = [r["mean_nees_confirmed"] for r in swarm]
        yield Row(
            f"`swarm-50` as built (σ = {num(sigma, 'g')} px), mean NEES of confirmed tracks, default settings",
            f"{NEES_BAND[0]:g} – {NEES_BAND[1]:g}",
            each(nees, ".2f"),
            all(v is not None and NEES_BAND[0] <= v <= NEES_BAND[1] for v in nees),
        )
    show = [r for r in runs if r["scenario"] == "lightshow-1000"]
    if show:
        yield Row(
            "`lightshow-1000`, NON-DEFAULT: the show's range band (`--min-range 70 --max-range 170`) and"
            " `--accel-std 10 --adaptive-max 1`",
            "MOTA ≥ 0.90",
            f"{each([r['mota'] for r in show], '.3f')} (IDF1 {each([r['idf1'] for r in show], '.3f')})",
            all(r["mota"] >= 0.90 for r in show),
        )


def occlusion_rows(doc: dict[str, Any]) -> Iterator[Row]:
    runs = doc.get("occlusion", [])
    target = "same ID, error in the gap ≤ 1 m"
    if not runs:
        yield _not_run("`occlusion`", target, "identity")
        return
    one_id = [len(r["track_ids"]) == 1 and r["gap_covered"] > 0.99 for r in runs]
    ids = (
        "same ID, whole gap covered, on every seed"
        if all(one_id)
        else (
            "track IDs "
            + " / ".join(str(r["track_ids"]) for r in runs)
            + ", gap covered "
            + each([100 * r["gap_covered"] for r in runs], ".0f")
            + " %"
        )
    )
    yield Row(
        f"`occlusion`, default settings, seeds {_seeds(runs)}",
        target,
        f"{ids}; {each([r['max_gap_error_m'] for r in runs], '.2f')} m",
        all(one_id) and all(r["max_gap_error_m"] is not None and r["max_gap_error_m"] <= 1.0 for r in runs),
    )


def speed_rows(doc: dict[str, Any]) -> Iterator[Row]:
    runs = [r for r in doc.get("speed", []) if r["motion"] == "cv"]
    target = " / ".join(f"{SPEED_TARGETS[n]:g}" for n in sorted(SPEED_TARGETS))
    case = (
        "tracker core, one core, 10 / 100 / 1000 drones (`MultiDroneTracker.step` on frames in memory; the 1000:"
        " `lightshow-1000` with the show's range band)"
    )
    if not runs:
        yield _not_run(case, f"≥ {target} frames/s", "speed")
        return
    by_n = {r["drones"]: r for r in runs}
    imm = {r["drones"]: r for r in doc.get("speed", []) if r["motion"] == "imm"}
    imm_text = f"; `--motion imm` {each([imm[n]['frames_per_s'] for n in sorted(imm)], '.0f')}" if imm else ""
    repeats = " / ".join(str(by_n[n]["repeats"]) for n in sorted(by_n))
    yield Row(
        f"{case}, best of {repeats} runs",
        f"≥ {target} frames/s",
        each([by_n[n]["frames_per_s"] for n in sorted(by_n)], ".0f") + imm_text,
        all(r["frames_per_s"] >= SPEED_TARGETS[r["drones"]] for r in runs),
    )


def cli_rows(doc: dict[str, Any]) -> Iterator[Row]:
    case = "`swarmtrack track`, 1000 drones × 300 frames (reading and writing included; the light show's flags)"
    if "cli" not in doc:
        yield _not_run(case, "≤ 10 s", "cli")
        return
    cli = doc["cli"]
    yield Row(case, f"≤ {cli['target_s']:g} s", f"{cli['wall_s']:.1f} s", cli["wall_s"] <= cli["target_s"])


def memory_rows(doc: dict[str, Any]) -> Iterator[Row]:
    if "memory" not in doc:
        yield _not_run("memory, 10 drones at 30 fps", "flat", "memory")
        return
    m = doc["memory"]
    rss = m["peak_rss_mb_per_minute"]
    yield Row(
        f"memory, {m['minutes']:g} minutes at {m['fps']:g} fps, {m['drones']} drones",
        f"flat (< {m['flat_below_mb']:g} MB growth after minute 1)",
        f"peak RSS {rss[1] if len(rss) > 1 else rss[0]:.1f} → {rss[-1]:.1f} MB"
        f" ({m['growth_after_minute_1_mb']:+.1f} MB)",
        m["growth_after_minute_1_mb"] < m["flat_below_mb"],
    )


def rows(doc: dict[str, Any]) -> Iterator[Row]:
    """Every row of the core table, in README's order."""
    yield from range_rows(doc)
    yield from identity_rows(doc)
    yield from occlusion_rows(doc)
    yield from fifty_rows(doc)
    yield from speed_rows(doc)
    yield from cli_rows(doc)
    yield from memory_rows(doc)
