"""README's tables of offline analysis, streams and Rerun, from the JSON of ``bench_offline.py``,
``bench_stream.py`` and ``bench_rerun.py`` (benchmarks/results/offline.json, stream.json, rerun.json).

Every comparison is against the tracker at its default settings (the benchmarks measure it so).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from figures_tables import Row, each

SMOOTH_RATIO = 0.5
IMM_LOWER = 0.30
IMM_HIGHER_PCT = 5.0
STREAM_TARGET_MS = {"swarm-50": 5.0, "lightshow-1000": 40.0}


def offline_rows(d: dict[str, Any]) -> Iterator[Row]:
    s = d["smooth_swarm50"]
    yield Row(
        "`--smooth` on `swarm-50` σ 0.5 px: position RMSE smoothed / causal, the default tracker "
        f"(seeds {each(s['seeds'], 'd')})",
        f"≤ {SMOOTH_RATIO:g}",
        f"{s['ratio']:.3f} ({each(s['causal_rmse_m'], '.4f')} m → {each(s['smoothed_rmse_m'], '.4f')} m)",
        s["ratio"] <= SMOOTH_RATIO,
    )
    a = d["smooth_airsim"]
    yield Row(
        "`--smooth` on `seed-airsim` 5.7–7.7 m, σ 2 px: range error smoothed / causal, the default tracker",
        f"≤ {SMOOTH_RATIO:g}",
        f"{a['ratio']:.3f} ({each(a['causal_range_error_pct'], '.2f')} % → "
        f"{each(a['smoothed_range_error_pct'], '.2f')} %)",
        a["ratio"] <= SMOOTH_RATIO,
    )
    for key, name, lower_is_target in (("imm_maneuver", "maneuver", True), ("imm_swarm50", "swarm-50", False)):
        runs = d[key]
        lower = [100.0 * r["rmse_lower_frac"] for r in runs]
        idsw = " / ".join(f"{r['cv_idsw']}→{r['imm_idsw']}" for r in runs)
        cv = each([r["cv_rmse_m"] for r in runs], ".3f")
        imm = each([r["imm_rmse_m"] for r in runs], ".3f")
        if lower_is_target:
            yield Row(
                f"`--motion imm` on `{name}` against the default CV tracker",
                f"RMSE ≥ {100 * IMM_LOWER:g} % lower, no extra IDSW",
                f"{each(lower, '.0f')} % lower (RMSE {cv} → {imm} m), IDSW {idsw}",
                all(v >= 100 * IMM_LOWER for v in lower) and all(r["imm_idsw"] <= r["cv_idsw"] for r in runs),
            )
        else:
            worse = [-v for v in lower]
            yield Row(
                f"`--motion imm` on `{name}` against the default CV tracker",
                f"RMSE ≤ {IMM_HIGHER_PCT:g} % higher",
                f"{each(worse, '+.0f')} % (RMSE {cv} → {imm} m), IDSW {idsw}",
                all(w <= IMM_HIGHER_PCT for w in worse),
            )
    if "report" in d:
        r = d["report"]
        yield Row(
            f"`swarmtrack report`, {r['minutes']:g}-minute `swarm-50` flight with truth ({r['rows']} rows)",
            "≤ 20 s",
            f"{r['seconds']:.1f} s",
            r["seconds"] <= 20.0,
        )


def stream_rows(d: dict[str, Any]) -> Iterator[Row]:
    clock = {"wall": "wall clock", "cpu": "CPU time of the tracking thread"}.get(d.get("clock", "wall"), "wall clock")
    for run in d["runs"]:
        scenario, f = run["scenario"], run["figures"]
        target = STREAM_TARGET_MS[scenario]
        zones = " with two zones" if run.get("assets") else ""
        whole = f["all"]
        yield Row(
            f"stream latency, `{scenario}`{zones}, every output at once, median / p99 ({clock},"
            f" GC {d.get('gc', 'as the product runs it')})",
            f"≤ {target:g} / ≤ {target:g} ms",
            f"{whole['median_ms']:.1f} / {whole['p99_ms']:.1f} ms (tracker step alone {f['step']['median_ms']:.1f}"
            f" / {f['step']['p99_ms']:.1f} ms)",
            whole["median_ms"] <= target and whole["p99_ms"] <= target,
        )


def rerun_rows(d: dict[str, Any]) -> Iterator[Row]:
    for f in d["file"]:
        limit_s = 15.0 if f["drones"] == 1000 else 30.0
        limit_mb = 200.0 if f["drones"] == 1000 else None
        yield Row(
            f"Rerun file, {f['drones']} drones × {f['seconds_of_flight']:g} s",
            f"≤ {limit_s:g} s" + (f", ≤ {limit_mb:g} MB" if limit_mb else ""),
            f"{f['wall_s']:.1f} s, {f['megabytes']:.0f} MB",
            f["wall_s"] <= limit_s and (limit_mb is None or f["megabytes"] <= limit_mb),
        )
    slow = d.get("tracking_slowdown_pct", {})
    if "live, worker process" in slow:
        pct = slow["live, worker process"]
        yield Row(
            "Rerun live (worker process), tracking slowdown on `swarm-50`", "≤ 20 %", f"{pct:+.0f} %", pct <= 20.0
        )
