"""swarmtrack batch at scale (issue 17): serial against two local Dask workers, archive size, and a
cross-flight query. Prints the figures against the targets:

* 100 flights of 1 min with 10 drones: two local workers on 2 cores >= 1.7x the serial speed,
  with identical results (every flight's tracks and events tables equal);
* archive size <= 40 % of the CSVs it holds (tracks.csv as ``swarmtrack track`` writes it, the
  events and the summary rows as CSV);
* a cross-flight query over the 100 flights in <= 1 s.

Run (the flights are simulated once, seeded, into --data, outside the repository):

    python benchmarks/bench_batch.py                          # 100 flights x 60 s x 10 drones
    python benchmarks/bench_batch.py --flights 20             # a smaller run
    python benchmarks/bench_batch.py --json /tmp/batch.json   # also every figure as JSON

On a machine that other sessions load, ``--speedup-flights K`` times serial against the workers
on the first K flights only, and ``--copies C`` builds the archive for the size and query figures
from those K flights' partitions, each copied C times under new flight ids (a partition is
compressed on its own, so K x C copies weigh and scan as K x C distinct flights of that kind);
the printout says when it does. CPU seconds (user + system of each run and all its workers) are
printed beside the wall times: with other load on the cores, the wall-clock speed-up partly
measures the scheduler's share, and the CPU seconds show the workers' own overhead.

Both runs go through the command line (``swarmtrack batch --serial`` and ``--workers 2``), so
each time includes Python start-up and, for the workers, starting the local cluster. The
tracks.csv each flight would have is rebuilt from the archive with ``TracksWriter``'s format;
flight 0 is also tracked by ``swarmtrack track`` and the two files are compared byte for byte.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.figures_provenance import provenance  # noqa: E402
from swarmtrack.io import write_json_atomic  # noqa: E402
from swarmtrack.io.table import FMT_COV, FMT_METRE, FMT_TIME, format_rows  # noqa: E402

#: the subprocesses run this checkout's code (and so do the workers they start)
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
NEGATIVE_ZERO = re.compile(r"(^|,)-0\.000000(?=,|$)", re.MULTILINE)
TARGET_SPEEDUP = 1.7
TARGET_SIZE_SHARE = 0.40
TARGET_QUERY_S = 1.0
QUERIES = {
    "tracks per flight, top speed (full scan of every flight's tracks)": (
        "SELECT flight, count(DISTINCT track_id) AS tracks, max(sqrt(vx*vx + vy*vy + vz*vz)) AS top_speed "
        "FROM tracks GROUP BY flight ORDER BY top_speed DESC"
    ),
    "worst flights with their lost-track events (flights JOIN events)": (
        "SELECT f.flight, f.mota, count(*) FILTER (WHERE e.kind = 'lost') AS lost FROM flights f "
        "LEFT JOIN events e USING (flight) GROUP BY f.flight, f.mota ORDER BY f.mota LIMIT 10"
    ),
    "coasting share per flight (tracks JOIN flights)": (
        "SELECT t.flight, avg((t.status = 'coasting')::INT) AS coasting, any_value(f.drones) AS drones "
        "FROM tracks t JOIN flights f USING (flight) GROUP BY t.flight ORDER BY coasting DESC"
    ),
}


def _simulate(job: tuple[str, int, float, int]) -> None:
    from swarmtrack.cli.simulate import simulate

    folder, seed, duration_s, drones = job
    simulate("swarm-50", seed, {"n_drones": drones, "duration_s": duration_s}, Path(folder))


def make_flights(data: Path, n: int, duration_s: float, drones: int, procs: int) -> list[Path]:
    """``n`` seeded swarm-50 flights (seed 1000 + i); existing complete folders are kept."""
    folders = [data / f"flight-{i:04d}" for i in range(n)]
    todo = [(str(f), 1000 + i, duration_s, drones) for i, f in enumerate(folders) if not (f / "scenario.json").exists()]
    if todo:
        start = time.perf_counter()
        with ProcessPoolExecutor(max_workers=procs) as pool:
            list(pool.map(_simulate, todo))
        print(f"simulated {len(todo)} flights in {time.perf_counter() - start:.0f} s -> {data}")
    return folders


class LoadSampler:
    """The 1-minute load average every ``every_s`` seconds while a run goes on (other sessions'
    processes share the cores: this says how many)."""

    def __init__(self, every_s: float = 5.0) -> None:
        self.samples: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(every_s,), daemon=True)

    def _run(self, every_s: float) -> None:
        while not self._stop.is_set():
            self.samples.append(os.getloadavg()[0])
            self._stop.wait(every_s)

    def __enter__(self) -> LoadSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def figures(self) -> dict[str, float]:
        return {"mean": statistics.fmean(self.samples), "min": min(self.samples), "max": max(self.samples)}


def _batch(flights: Path, archive: Path, *extra: str, env: dict | None = None) -> dict:
    """Wall seconds, CPU seconds (user + system, the run and every worker it started) and the
    load average during the run."""
    cmd = [sys.executable, "-m", "swarmtrack.cli", "batch", str(flights), "--out", str(archive), "--progress", "off"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    with LoadSampler() as load:
        done = subprocess.run([*cmd, *extra], capture_output=True, text=True, cwd=ROOT, env=env or ENV)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        sys.exit(f"batch failed ({done.returncode}): {done.stderr.strip() or done.stdout.strip()}")
    print("  " + done.stdout.strip())
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "load_1min": load.figures(), **flight_cpu(archive)}


def flight_cpu(archive: Path) -> dict:
    """CPU and wall seconds the flights themselves took on their workers (the summary's ``cpu_s``,
    ``wall_s``): what the run spent outside them is its overhead (start-up, scheduling, transfer)."""
    import pyarrow.parquet as pq

    rows = [
        pq.read_table(p, columns=["cpu_s", "wall_s"]).to_pylist()[0] for p in archive.glob("flight=*/summary.parquet")
    ]
    return {
        "flights_cpu_s": sum(r["cpu_s"] for r in rows),
        "flights_wall_s": sum(r["wall_s"] for r in rows),
        "per_flight_cpu_s": statistics.fmean(r["cpu_s"] for r in rows),
    }


def copy_partitions(src: Path, dst: Path, copies: int) -> list[str]:
    """An archive holding each flight of ``src`` ``copies`` times (ids ``<flight>-c<k>``)."""
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("flight=*"))
    names = []
    for part in sorted(src.glob("flight=*")):
        for k in range(copies):
            name = f"{part.name.split('=', 1)[1]}-c{k}"
            shutil.copytree(part, dst / f"flight={name}")
            names.append(name)
    return names


def identical(a: Path, b: Path, flights: list[str]) -> bool:
    import pyarrow.parquet as pq

    for flight in flights:
        for table in ("tracks", "events"):
            if not pq.read_table(a / f"flight={flight}" / f"{table}.parquet").equals(
                pq.read_table(b / f"flight={flight}" / f"{table}.parquet")
            ):
                print(f"  DIFFERENT: {flight} {table}")
                return False
    return True


def tracks_csv_text(archive: Path, flight: str) -> str:
    """The flight's tracks.csv as ``TracksWriter`` writes it, rebuilt from the archive."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    t = pq.read_table(archive / f"flight={flight}" / "tracks.parquet")
    t = t.sort_by([("frame", "ascending"), ("track_id", "ascending")])
    names = ["frame", "time", "track_id", "x", "y", "z", "vx", "vy", "vz", "status"]
    cov = ["var_x", "var_y", "var_z", "cov_xy", "cov_xz", "cov_yz"]
    fmt = ",".join(["%d", FMT_TIME, "%d"] + [FMT_METRE] * 6 + ["%s"] + [FMT_COV] * 6) + "\n"
    # DECIMAL(18, 6) -> float64 is the nearest double to the decimal, as float() of the CSV text
    columns = [(t[n].cast(pa.float64()) if pa.types.is_decimal(t[n].type) else t[n]).to_pylist() for n in names + cov]
    return ",".join(names + cov) + "\n" + format_rows(fmt, columns)


def csv_bytes(archive: Path, flights: list[str], work: Path) -> dict[str, int]:
    """Bytes of the CSVs the archive holds: tracks.csv per flight, the events and summary rows."""
    import duckdb

    sizes: dict[bytes, int] = {}  # copies of one partition are one file's bytes: rebuilt once
    tracks = 0
    for flight in flights:
        digest = (archive / f"flight={flight}" / "tracks.parquet").read_bytes()
        if digest not in sizes:
            sizes[digest] = len(tracks_csv_text(archive, flight).encode())
        tracks += sizes[digest]
    out = {"tracks_csv": tracks}
    for table, view in (("events", "events"), ("summary", "flights")):
        path = work / f"{table}.csv"
        con = duckdb.connect()
        con.execute(
            f"COPY (SELECT * FROM read_parquet('{archive}/flight=*/{table}.parquet', hive_partitioning = true)) "
            f"TO '{path}' (HEADER)"
        )
        out[f"{view}_csv"] = path.stat().st_size
    return out


def archive_bytes(archive: Path) -> int:
    return sum(p.stat().st_size for p in archive.rglob("*") if p.is_file())


def check_tracks_csv(folder: Path, archive: Path, work: Path) -> dict:
    """Flight 0 tracked by ``swarmtrack track`` against its tracks.csv rebuilt from the archive:
    byte-identical, and identical once ``-0.000000`` reads ``0.000000`` (a DECIMAL column has no
    negative zero: a value in (-5e-7, 0) that tracks.csv writes as -0.000000 comes back as 0)."""
    out = work / "tracks-flight0.csv"
    cmd = ["track", "--rig", str(folder / "rig.json"), "--detections", str(folder / "detections.csv")]
    subprocess.run(
        [sys.executable, "-m", "swarmtrack.cli", *cmd, "--out", str(out)],
        check=True,
        capture_output=True,
        cwd=ROOT,
        env=ENV,
    )
    written, rebuilt = out.read_text(), tracks_csv_text(archive, folder.name)
    unsigned = NEGATIVE_ZERO.sub(r"\g<1>0.000000", written)
    return {
        "bytes_identical": written == rebuilt,
        "identical_but_negative_zeros": unsigned == rebuilt,
        "negative_zero_cells": len(NEGATIVE_ZERO.findall(written)),
        "rows": written.count("\n") - 1,
    }


def time_queries(archive: Path, repeats: int) -> dict[str, dict]:
    from swarmtrack.archive.query import connect

    figures = {}
    for label, sql in QUERIES.items():
        times, rows = [], 0
        for _ in range(repeats):
            start = time.perf_counter()
            con = connect(archive)  # a fresh connection each time: the views' file listing counts
            rows = len(con.sql(sql).fetchall())
            times.append(time.perf_counter() - start)
            con.close()
        figures[label] = {"median_s": statistics.median(times), "max_s": max(times), "rows": rows}
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "swarmtrack.cli", "archive", "query", str(archive), next(iter(QUERIES.values()))],
        check=True,
        capture_output=True,
        cwd=ROOT,
        env=ENV,
    )
    figures["cli wall (Python start-up included), first query"] = {"median_s": time.perf_counter() - start}
    return figures


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--flights", type=int, default=100)
    p.add_argument("--duration", type=float, default=60.0, help="seconds per flight")
    p.add_argument("--drones", type=int, default=10)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--data", type=Path, default=Path("/tmp/swarmtrack-bench-batch"))
    p.add_argument("--repeats", type=int, default=5, help="runs of each query")
    p.add_argument("--speedup-flights", type=int, help="time serial against the workers on this many flights")
    p.add_argument("--copies", type=int, default=1, help="size/query archive: each timed flight this many times")
    p.add_argument(
        "--profiler-too",
        action="store_true",
        help="also time the workers with Dask's statistical profiler on (Dask's default; swarmtrack turns it off)",
    )
    p.add_argument("--json", type=Path, help="also write every figure here (with the run's provenance)")
    args = p.parse_args()
    started = provenance()
    tag = f"{args.flights}x{args.duration:g}s-{args.drones}d"
    flights_dir = args.data / f"flights-{args.duration:g}s-{args.drones}d"
    folders = make_flights(flights_dir, args.flights, args.duration, args.drones, procs=args.workers)
    timed = folders[: args.speedup_flights or len(folders)]
    selected = args.data / f"selected-{len(timed)}-of-{tag}"
    selected.mkdir(parents=True, exist_ok=True)
    for folder in timed:  # a folder holding exactly these flights
        link = selected / folder.name
        if not link.exists():
            link.symlink_to(folder)
    work = args.data / f"runs-{tag}"
    subprocess.run(["rm", "-rf", str(work)], check=True)
    work.mkdir(parents=True)
    print(
        f"{len(timed)} flights x {args.duration:g} s x {args.drones} drones timed; {os.cpu_count()} CPUs, "
        f"load average {os.getloadavg()[0]:.1f} at start"
    )
    serial = _batch(selected, work / "serial", "--serial")
    dask = _batch(selected, work / "dask", "--workers", str(args.workers))
    serial_s, serial_cpu, dask_s, dask_cpu = serial["wall_s"], serial["cpu_s"], dask["wall_s"], dask["cpu_s"]
    profiled = None
    if args.profiler_too:
        env = {**ENV, "SWARMTRACK_BATCH_PROFILE": "1"}
        profiled = _batch(selected, work / "dask-profiled", "--workers", str(args.workers), env=env)
        print(
            f"  with Dask's profiler: {profiled['wall_s']:.1f} s wall, {profiled['cpu_s']:.1f} CPU-s, "
            f"{profiled['per_flight_cpu_s']:.2f} CPU-s per flight (without: {dask['per_flight_cpu_s']:.2f})"
        )
    load = os.getloadavg()
    names = [f.name for f in timed]
    same = identical(work / "serial", work / "dask", names)
    speedup = serial_s / dask_s
    sized = work / "dask"
    if args.copies > 1:
        names = copy_partitions(work / "dask", work / "copies", args.copies)
        sized = work / "copies"
        print(f"size and query archive: the {len(timed)} timed flights x {args.copies} copies = {len(names)} flights")
    held = csv_bytes(sized, names, work)
    size = archive_bytes(sized)
    inputs = sum((f / n).stat().st_size for f in timed for n in ("detections.csv", "truth.csv")) * args.copies
    csv_check = check_tracks_csv(folders[0], work / "dask", work)
    csv_ok = csv_check["identical_but_negative_zeros"]
    queries = time_queries(sized, args.repeats)
    worst_query = max(q["median_s"] for k, q in queries.items() if not k.startswith("cli"))
    print(
        f"CPU seconds (user + system): serial {serial_cpu:.1f}, {args.workers} workers {dask_cpu:.1f} "
        f"(x{dask_cpu / serial_cpu:.2f}); inside the flights: serial {serial['flights_cpu_s']:.1f} "
        f"({serial['per_flight_cpu_s']:.2f} per flight), workers {dask['flights_cpu_s']:.1f} "
        f"({dask['per_flight_cpu_s']:.2f} per flight); outside them (start-up, scheduling): serial "
        f"{serial_cpu - serial['flights_cpu_s']:.1f}, workers {dask_cpu - dask['flights_cpu_s']:.1f}"
    )
    # on free cores the workers' wall time is their CPU time spread over them: the load-free estimate
    cpu_bound = serial_cpu / (dask_cpu / args.workers)
    print(
        f"load average (1 min) during the runs: serial {serial['load_1min']['mean']:.1f}, workers "
        f"{dask['load_1min']['mean']:.1f}; CPU-bound speed-up (serial CPU / (workers' CPU / {args.workers})): "
        f"{cpu_bound:.2f}x"
    )
    print(
        f"serial: {serial_s:.1f} s   {args.workers} local workers: {dask_s:.1f} s   speed-up {speedup:.2f}x "
        f"(target >= {TARGET_SPEEDUP}x)   identical results: {same}   load average 1/5/15 min at end: "
        f"{load[0]:.1f}/{load[1]:.1f}/{load[2]:.1f}"
    )
    share = size / sum(held.values())
    print(
        f"archive {size / 1e6:.1f} MB against the CSVs it holds {sum(held.values()) / 1e6:.1f} MB "
        f"({', '.join(f'{k} {v / 1e6:.1f} MB' for k, v in held.items())}): {100 * share:.1f} % "
        f"(target <= {100 * TARGET_SIZE_SHARE:.0f} %); input CSVs (detections, truth) {inputs / 1e6:.1f} MB; "
        f"tracks.csv rebuilt from the archive equals swarmtrack track's: bytes {csv_check['bytes_identical']}, "
        f"values {csv_ok} ({csv_check['negative_zero_cells']} cells of -0.000000 in {csv_check['rows']} rows)"
    )
    for label, q in queries.items():
        print(f"query: {label}: median {q['median_s'] * 1e3:.0f} ms" + (f" ({q['rows']} rows)" if "rows" in q else ""))
    print(f"slowest query median {worst_query * 1e3:.0f} ms (target <= {TARGET_QUERY_S * 1e3:.0f} ms)")
    figures = {
        "benchmark": "bench_batch", "quick": False, "provenance": started,
        "serial": serial, "dask": dask, "dask_with_profiler": profiled, "cpu_bound_speedup": cpu_bound,
        "flights_timed": len(timed), "flights_sized": len(names), "copies": args.copies, "duration_s": args.duration,
        "drones": args.drones, "workers": args.workers, "serial_s": serial_s, "dask_s": dask_s,
        "serial_cpu_s": serial_cpu, "dask_cpu_s": dask_cpu, "speedup": speedup, "identical": same, "load_avg_end": list(load),
        "archive_bytes": size, "csv_bytes": held, "size_share": share, "input_csv_bytes": inputs,
        "tracks_csv_identical": csv_ok, "tracks_csv_check": csv_check, "queries": queries,
    }  # fmt: skip
    if args.json:
        write_json_atomic(args.json, figures)
    ok = same and csv_ok and speedup >= TARGET_SPEEDUP and share <= TARGET_SIZE_SHARE and worst_query <= TARGET_QUERY_S
    print("targets met" if ok else "targets NOT all met")
    return 0


if __name__ == "__main__":
    sys.exit(main())
