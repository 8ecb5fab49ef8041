"""README's two issue-13 tables, from ``benchmarks/bench_random.py --json`` (benchmarks/results/random.json).

``random_table``: each seed set's median / worst decile over seeds (the oracle's beside them),
targets judged on the held-out set (the development set is the one looked at while tuning).
``network_table``: the consumer-camera network, one column per seed.
"""

from __future__ import annotations

from typing import Any

from figures_tables import FiguresError, grid, num, verdict

SOURCE = "benchmarks/results/random.json"
MOTA_MEDIAN, MOTA_P10 = 0.97, 0.90
RATIO_MEDIAN = 1.5
NEES_BAND = (2.0, 4.5)
WITHIN_TARGET = 0.95
BAND_ERROR_TARGET_M = 0.15
SET_NAMES = {"development": "development", "held-out": "held-out", "seeds": "seeds"}


def _seed_text(seeds: list[int]) -> str:
    seeds = sorted(seeds)
    if seeds and seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 1:
        return f"{seeds[0]}–{seeds[-1]}"
    return ", ".join(str(s) for s in seeds)


def _judged(sets: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """The set the targets are judged on: held-out when the run had it, else the only set."""
    name = "held-out" if "held-out" in sets else next(iter(sets))
    return name, sets[name]["summary"]


def random_table(doc: dict[str, Any]) -> str:
    sets = doc.get("sets") or {}
    if not sets:
        raise FiguresError(f"{SOURCE}: no seed sets (run bench_random without --no-network alone)")
    names = list(sets)
    judged_name, judged = _judged(sets)

    def cell(key: str, oracle: str | None, spec: str, unit: str = "") -> list[str]:
        out = []
        for name in names:
            s = sets[name]["summary"]
            text = f"{num(s[key]['median'], spec)} / {num(s[key]['worst_decile'], spec)}{unit}"
            if oracle:
                text += f" ({num(s[oracle]['median'], spec)} / {num(s[oracle]['worst_decile'], spec)})"
            out.append(text)
        return out

    def mota_met(s: dict[str, Any], key: str) -> bool:
        return s[key]["median"] >= MOTA_MEDIAN and s[key]["worst_decile"] >= MOTA_P10

    mota_ok = mota_met(judged, "mota")
    oracle_ok = mota_met(judged, "oracle_mota")
    ratio = judged["rmse_ratio"]["median"]
    # The issue's band 2-4.5 brackets 3, the mean (ANEES) of a consistent filter's 3-D NEES:
    # judged on each seed's mean over rows; the median over rows (2.37 when consistent) is shown
    # beside it as the shape of the distribution.
    nees_mean = judged["nees_mean"]["median"]
    rows = [
        [
            "MOTA",
            *cell("mota", "oracle_mota", ".3f"),
            f"median ≥ {MOTA_MEDIAN:.2f}, p10 ≥ {MOTA_P10:.2f}",
            verdict(mota_ok) + f" (oracle: {verdict(oracle_ok)})",
        ],
        ["IDF1", *cell("idf1", "oracle_idf1", ".3f"), "", ""],
        ["ID switches per drone-minute", *cell("idsw_per_drone_min", None, ".2f"), "", ""],
        ["position RMSE", *cell("rmse_m", "oracle_rmse_m", ".3f", " m"), "", ""],
        [
            "RMSE / oracle RMSE",
            *cell("rmse_ratio", None, ".2f"),
            f"median ≤ {RATIO_MEDIAN:g}",
            verdict(ratio <= RATIO_MEDIAN),
        ],
        [
            "NEES of confirmed tracks: mean over rows, ANEES (oracle)",
            *cell("nees_mean", "oracle_nees_mean", ".2f"),
            f"median over seeds {NEES_BAND[0]:g}–{NEES_BAND[1]:g} (consistent: 3)",
            verdict(NEES_BAND[0] <= nees_mean <= NEES_BAND[1]),
        ],
        [
            "NEES of confirmed tracks: median over rows (oracle)",
            *cell("nees_median", "oracle_nees_median", ".2f"),
            "(consistent: 2.37; lower: most rows' covariance errs large, a few small)",
            "",
        ],
        ["MOTA, every visible row counted (oracle)", *cell("mota_1m", "oracle_mota_1m", ".3f"), "reference", ""],
    ]
    header = [
        "figure",
        *(f"{SET_NAMES.get(n, n)} {_seed_text(sets[n]['seeds'])}" for n in names),
        "target",
        f"met ({judged_name})",
    ]
    return grid(header, rows)


def network_table(doc: dict[str, Any]) -> str:
    network = doc.get("network") or {}
    runs = [(name, r) for name, part in network.items() for r in sorted(part["rows"], key=lambda r: r["seed"])]
    overlay = {(name, r["seed"]): r for name, part in network.items() for r in part.get("overlay", [])}
    if not runs:
        raise FiguresError(f"{SOURCE}: no consumer-network runs (run bench_random without --no-network/--seeds)")

    def pct(v: float | None) -> str:
        return "n/a" if v is None else f"{100 * v:.1f} %"

    within = [r["within_1m"] for _, r in runs]
    band = [r["median_err_band_m"] for _, r in runs]
    ids = [r["max_ids_per_drone"] for _, r in runs]
    rows = [
        [
            "truth rows with a track within 1 m (rows some camera sees; oracle)",
            *(f"{pct(r['within_1m'])} ({pct(r['oracle']['within_1m'])})" for _, r in runs),
            f"≥ {100 * WITHIN_TARGET:g} %",
            verdict(all(v is not None and v >= WITHIN_TARGET for v in within)),
        ],
        ["the same, rows two cameras see", *(pct(r["within_1m_views2"]) for _, r in runs), "", ""],
        [
            "track IDs matched to the drone",
            *(str(r["max_ids_per_drone"]) for _, r in runs),
            "1",
            verdict(all(v == 1 for v in ids)),
        ],
        [
            "median 3-D error at 60–90 m from the nearest camera",
            *(f"{num(r['median_err_band_m'], '.3f')} m" for _, r in runs),
            f"≤ {BAND_ERROR_TARGET_M:g} m",
            verdict(all(v is not None and v <= BAND_ERROR_TARGET_M for v in band)),
        ],
    ]
    over = [overlay.get((name, r["seed"])) for name, r in runs]
    if any(over):
        seconds = {o["overlay"] for o in over if o}
        rows.append(
            [
                f"four drones at once ({', '.join(sorted(seconds))}): MOTA / IDF1",
                *(f"{num(o['mota'], '.2f')} / {num(o['idf1'], '.2f')}" if o else "not run" for o in over),
                "(on real data elsewhere: ≥ 0.85 / ≥ 0.7)",
                "",
            ]
        )
    header = ["figure", *(f"{SET_NAMES.get(name, name)} {r['seed']}" for name, r in runs), "target", "met"]
    return grid(header, rows)
