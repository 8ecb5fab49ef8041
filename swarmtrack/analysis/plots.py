"""The PNG plots of ``swarmtrack report`` (matplotlib, no pyplot state: one ``Figure`` each).

``top_view.png``       x-y of every track, coloured and labelled by ID, cameras and their
                       frusta, the protected zones (sphere: its circle; polygon prism: its polygon)
``side_view.png``      distance ahead of the rig (horizontal component of the mean optical
                       axis) against altitude z, same colours and labels, the zones' side outlines
``range_vs_time.png``  range from the rig centre against time, one line per track, labelled
``swarm_count.png``    tracks reported per frame
``error_vs_range.png`` with truth: position error and relative range error against truth
                       range, the Cramér–Rao curve ``σ_Z ≈ Z² √2 σ/(f B)`` and the paper's
                       12–33 % at 5.7–7.7 m
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon, Rectangle

from geometry.rig import Rig
from swarmtrack.analysis.ranges import PAPER_BAND, cramer_rao_range_std_m, rig_centre, stereo_geometry

_DPI = 110
_MAX_SCATTER = 20_000
#: at most this many track-ID labels per plot (the longest tracks), so a swarm stays legible
MAX_ID_LABELS = 40


def write_plots(
    out: Path,
    tracks: Mapping[str, np.ndarray],
    rig: Rig,
    count: Mapping[str, np.ndarray],
    report: Mapping[str, Any],
    pairs: Any,
    *,
    zones: Sequence[Any] = (),
) -> list[str]:
    """Write the PNGs into ``out``; returns their file names. ``zones``: the protected zones
    (``swarmtrack.io.assets`` sphere and polygon-prism zones), drawn in both views."""
    paths = _track_paths(tracks)
    files = [
        _views(out, paths, rig, "top", zones),
        _views(out, paths, rig, "side", zones),
        _range_vs_time(out, paths, rig),
        _swarm_count(out, count),
    ]
    if pairs is not None:
        files.append(_error_vs_range(out, pairs, rig, report["pixel_sigma_px"]))
    return files


def _track_paths(tracks: Mapping[str, np.ndarray]) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(track id, times (n,), positions (n, 3)) per track, in time order."""
    tid = np.asarray(tracks["track_id"], np.int64)
    t = np.asarray(tracks["time_s"], np.float64)
    pos = np.asarray(tracks["position"], np.float64).reshape(-1, 3)
    order = np.lexsort((t, tid))
    tid, t, pos = tid[order], t[order], pos[order]
    cuts = np.flatnonzero(np.diff(tid)) + 1
    return [
        (int(ids[0]), tt, pp)
        for ids, tt, pp in zip(np.split(tid, cuts), np.split(t, cuts), np.split(pos, cuts))
        if ids.size
    ]


def _colours(ids: list[int]) -> np.ndarray:
    from matplotlib import colormaps

    return colormaps["tab20"](np.asarray(ids) % 20)


def _save(fig: Figure, out: Path, name: str) -> str:
    fig.savefig(out / name, dpi=_DPI)
    return name


def _side_axis(rig: Rig) -> np.ndarray:
    """Unit horizontal direction the rig looks along (x when it looks straight up or down)."""
    f = np.mean([cam.R[2] for cam in rig.cameras], axis=0)
    f[2] = 0.0
    n = np.linalg.norm(f)
    return f / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])


def _frusta(rig: Rig, depth_m: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """(centre (3,), far corners (4, 3)) per camera, the far plane ``depth_m`` ahead."""
    out = []
    for cam in rig.cameras:
        corners = np.array([[0, 0], [cam.width, 0], [cam.width, cam.height], [0, cam.height]], float)
        centre, d = cam.rays(corners)
        along = d @ cam.R[2]
        out.append((centre, centre + d * (depth_m / along)[:, None]))
    return out


def _label_ids(ax: Any, paths, xy_of) -> None:
    """The ID of each of the ``MAX_ID_LABELS`` longest tracks at its last point."""
    longest = sorted(paths, key=lambda p: -p[1].size)[:MAX_ID_LABELS]
    colours = _colours([i for i, _, _ in longest])
    for (tid, t, p), colour in zip(longest, colours):
        x, y = xy_of(t, p)[-1]
        ax.annotate(str(tid), (x, y), xytext=(2, 2), textcoords="offset points", fontsize=7, color=colour)


def _draw_zones(ax: Any, zones: Sequence[Any], which: str, centre: np.ndarray, ahead: np.ndarray, z_lim) -> None:
    """Sphere zones as circles; polygon prisms as their polygon (top) or the span of their
    vertices ahead of the rig between their altitudes (side; an open altitude clipped to the plot)."""
    from swarmtrack.io.assets import SphereZone

    for k, z in enumerate(zones):
        style: dict[str, Any] = dict(
            facecolor="C3", edgecolor="C3", alpha=0.15, lw=1.2, label="protected zones" if k == 0 else None
        )
        if isinstance(z, SphereZone):
            c = z.center_m
            at = (c[0], c[1]) if which == "top" else (float((c - centre) @ ahead), c[2])
            patch: Any = Circle(at, max(z.radius_m, 0.3), **style)
            label_at = at
        elif which == "top":
            patch = Polygon(z.vertices_m, closed=True, **style)
            label_at = tuple(z.vertices_m.mean(axis=0))
        else:
            d = (np.column_stack([z.vertices_m, np.zeros(len(z.vertices_m))]) - centre)[:, :2] @ ahead[:2]
            lo = z.min_alt_m if np.isfinite(z.min_alt_m) else z_lim[0]
            hi = z.max_alt_m if np.isfinite(z.max_alt_m) else z_lim[1]
            patch = Rectangle((float(d.min()), lo), float(d.max() - d.min()), hi - lo, **style)
            label_at = (float(d.mean()), 0.5 * (lo + hi))
        ax.add_patch(patch)
        ax.annotate(z.name, label_at, fontsize=8, color="C3", ha="center")


def _views(out: Path, paths, rig: Rig, which: str, zones: Sequence[Any] = ()) -> str:
    return _save(view_figure(paths, rig, which, zones), out, f"{which}_view.png")


def view_figure(paths, rig: Rig, which: str, zones: Sequence[Any] = ()) -> Figure:
    """The top (``which="top"``) or side view of ``paths`` (as ``_track_paths`` returns them)."""
    centre = rig_centre(rig)
    ahead = _side_axis(rig)

    def plane(p: np.ndarray) -> np.ndarray:
        return p[:, :2] if which == "top" else np.column_stack([(p - centre) @ ahead, p[:, 2]])

    fig = Figure(figsize=(8, 6.5 if which == "top" else 4.5))
    ax = fig.add_subplot()
    if paths:
        ax.add_collection(
            LineCollection([plane(p) for _, _, p in paths], colors=_colours([i for i, _, _ in paths]), linewidths=1.0)
        )
    far = max([float(np.linalg.norm(p - centre, axis=1).max()) for _, _, p in paths] + [5.0]) * 1.1
    for k, (c, corners) in enumerate(_frusta(rig, far)):
        c2, q = plane(c[None])[0], plane(corners)
        for j in range(4):
            ax.plot([c2[0], q[j, 0]], [c2[1], q[j, 1]], color="0.55", lw=0.7, zorder=1)
        ax.plot(*np.vstack([q, q[:1]]).T, color="0.55", lw=0.7, zorder=1)
        ax.plot(*c2, marker="^", color="k", ms=7, zorder=3, label="cameras" if k == 0 else None)
    if paths:
        _label_ids(ax, paths, lambda t, p: plane(p))
    z_all = np.concatenate([p[:, 2] for _, _, p in paths]) if paths else np.zeros(1)
    _draw_zones(ax, zones, which, centre, ahead, (float(z_all.min()) - 1.0, float(z_all.max()) + 1.0))
    ax.autoscale_view()
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)" if which == "top" else "distance ahead of the rig (m)")
    ax.set_ylabel("y (m)" if which == "top" else "altitude z (m)")
    ax.set_title(
        f"{'Top' if which == 'top' else 'Side'} view: {len(paths)} tracks (colour and label = track ID), camera frusta"
        + (", protected zones" if zones else "")
    )
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def _range_vs_time(out: Path, paths, rig: Rig) -> str:
    centre = rig_centre(rig)
    fig = Figure(figsize=(8, 4.5))
    ax = fig.add_subplot()
    if paths:
        lines = [np.column_stack([t, np.linalg.norm(p - centre, axis=1)]) for _, t, p in paths]
        ax.add_collection(LineCollection(lines, colors=_colours([i for i, _, _ in paths]), linewidths=1.0))
        _label_ids(ax, paths, lambda t, p: np.column_stack([t, np.linalg.norm(p - centre, axis=1)]))
        ax.autoscale_view()
    ax.set_xlabel("time (s)")
    ax.set_ylabel("range from the rig centre (m)")
    ax.set_title("Range vs time, one line per track (colour and label = track ID)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, out, "range_vs_time.png")


def _swarm_count(out: Path, count: Mapping[str, np.ndarray]) -> str:
    fig = Figure(figsize=(8, 3.2))
    ax = fig.add_subplot()
    ax.step(count["time_s"], count["tracks"], where="post", color="C0")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("tracks")
    ax.set_title("Tracks reported per frame (confirmed + coasting)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, out, "swarm_count.png")


def _error_vs_range(out: Path, pairs: Any, rig: Rig, pixel_sigma_px: float) -> str:
    f, B = stereo_geometry(rig)
    r = pairs.truth_range_m
    stride = max(1, r.size // _MAX_SCATTER)  # deterministic thinning for the scatter only
    fig = Figure(figsize=(11, 4.5))
    ax_abs, ax_rel = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    grid = np.linspace(max(float(r.min()) * 0.9, 0.1), float(r.max()) * 1.05, 200) if r.size else np.linspace(1, 10, 2)
    crb = cramer_rao_range_std_m(grid, focal_px=f, baseline_m=B, pixel_sigma_px=pixel_sigma_px)
    ax_abs.scatter(
        r[::stride], pairs.distance_m[::stride], s=2, alpha=0.3, color="C0", rasterized=True, label="3D position error"
    )
    ax_abs.plot(grid, crb, color="C3", label=f"Cramér–Rao σ_Z (one frame, σ={pixel_sigma_px:g} px)")
    ax_abs.set_xlabel("truth range (m)")
    ax_abs.set_ylabel("error (m)")
    ax_rel.scatter(
        r[::stride],
        pairs.range_error_pct[::stride],
        s=2,
        alpha=0.3,
        color="C0",
        rasterized=True,
        label="|range error| / range",
    )
    ax_rel.plot(grid, 100 * crb / grid, color="C3", label="Cramér–Rao σ_Z / Z")
    (lo, hi), (e_lo, e_hi) = PAPER_BAND["range_m"], PAPER_BAND["error_pct"]
    ax_rel.add_patch(
        Rectangle(
            (lo, e_lo),
            hi - lo,
            e_hi - e_lo,
            color="C1",
            alpha=0.25,
            label=f"paper: {e_lo:g}–{e_hi:g} % at {lo:g}–{hi:g} m",
        )
    )
    ax_rel.set_xlabel("truth range (m)")
    ax_rel.set_ylabel("relative range error (%)")
    for ax in (ax_abs, ax_rel):
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8, loc="upper left")
    fig.suptitle(f"Error vs range ({r.size} matches, f = {f:.0f} px, B = {B:.2f} m)")
    fig.tight_layout()
    return _save(fig, out, "error_vs_range.png")
