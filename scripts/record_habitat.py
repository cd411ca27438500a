#!/usr/bin/env python3
"""Record a scene with habitat-sim into a recording folder, which `vln record --from-folder`
packs into a vln scene capture (docs/format.md, "Writing a recorder"):

    python scripts/record_habitat.py --scene mp3d/<scan>/<scan>.glb --dataset r2r-ce \\
        --connectivity connectivity/<scan>_connectivity.json --out rec/<scan>.r2r-ce
    vln record --from-folder rec/<scan>.r2r-ce --out episodes/scenes/<scan>.r2r-ce.mcap

Per floor (found from the navmesh islands' heights): the navigability map sampled with
`is_navigable` at the centres of a 5 cm grid, its largest 4-connected region kept; the
observation lattice by vln's rule (`synth::rasterize::lattice`: the points of a 0.5 m grid on
multiples of the spacing whose map cell is navigable); six 90 degree RGB and depth faces per
node at sensor height; the navigation graph from R2R's connectivity file when given, else left
to vln (its map rule, as `vln record --mesh`). Every simulator call goes through
scripts/habitat_backend.py's `Backend`. `--backend capture --scene X.mcap` answers those calls
from an existing capture (scripts/capture_backend.py): the test of this script.

This script has never been run against habitat-sim (it cannot be installed where it was
written); the capture backend has run it end to end.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import deque
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

RECORDING_FORMAT, RECORDING_VERSION = "vln-recording", 1

# vln's built-in profiles (src/profile.rs, docs/format.md "The sensor profile"); the
# end-to-end test compares them with the capture's.
PROFILES = {
    "r2r-ce": {
        "name": "r2r-ce", "rgb_width": 224, "rgb_height": 224, "depth_width": 256, "depth_height": 256,
        "hfov_deg": 90.0, "sensor_height": 1.25, "min_depth": 0.0, "max_depth": 10.0, "depth_unit": "normalized",
        "turn_angle_deg": 15.0, "forward_step": 0.25, "agent_radius": 0.1, "agent_height": 1.5, "allow_sliding": True,
    },
    "rxr-ce": {
        "name": "rxr-ce", "rgb_width": 224, "rgb_height": 224, "depth_width": 256, "depth_height": 256,
        "hfov_deg": 63.0, "sensor_height": 0.88, "min_depth": 0.0, "max_depth": 10.0, "depth_unit": "normalized",
        "turn_angle_deg": 30.0, "forward_step": 0.25, "agent_radius": 0.18, "agent_height": 0.88, "allow_sliding": False,
    },
}


class RecordProblem(Exception):
    pass


def components(cells):
    """4-connected components of a bool grid as (rows, cols) arrays, numbered in row-major
    order of their first cell (vln's `rasterize::components` order)."""
    h, w = cells.shape
    label = np.zeros((h, w), dtype=np.int32)
    out = []
    for r0, c0 in zip(*np.nonzero(cells)):
        if label[r0, c0]:
            continue
        n = len(out) + 1
        label[r0, c0] = n
        q, rows, cols = deque([(r0, c0)]), [], []
        while q:
            r, c = q.popleft()
            rows.append(r)
            cols.append(c)
            for rr, cc in ((r, c - 1), (r, c + 1), (r - 1, c), (r + 1, c)):
                if 0 <= rr < h and 0 <= cc < w and cells[rr, cc] and not label[rr, cc]:
                    label[rr, cc] = n
                    q.append((rr, cc))
        out.append((np.array(rows, dtype=np.int64), np.array(cols, dtype=np.int64)))
    return out


def keep_largest(cells):
    """vln's keep_largest_component: the largest region, the first in row-major order on ties."""
    comps = components(cells)
    out = np.zeros_like(cells, dtype=bool)
    if comps:
        rows, cols = max(comps, key=len_of)  # max keeps the first of equal sizes
        out[rows, cols] = True
    return out


def len_of(comp):
    return len(comp[0])


def find_floors(backend, min_area, agent_height):
    """Floor heights from the navmesh: each island of at least `min_area` m² at its vertices'
    median height, largest first; one within `agent_height` of a floor already taken (a bed,
    a table top) is not a floor of its own (the rule of `vln record --mesh`). Increasing y."""
    islands = []
    for i in range(backend.num_islands()):
        area = backend.island_area(i)
        v = backend.island_vertices(i)
        if area >= min_area and len(v):
            islands.append((area, i, float(np.median(v[:, 1]))))
    taken = []
    for area, _, y in sorted(islands, key=lambda t: (-t[0], t[1])):
        if all(abs(y - t) >= agent_height for t in taken):
            taken.append(y)
    return sorted(taken)


def grid_of(lo, hi, res):
    """The map grid over the navmesh bounds: origin on a multiple of the resolution (so maps
    of one scene line up, as vln's do), cells from the one holding `lo` to the one holding `hi`."""
    n0 = math.floor(lo / res)
    origin = n0 * res
    count = math.floor((hi - origin) / res) + 1
    return origin, count


def navmap(backend, y, x0, z0, w, h, res, max_y_delta):
    xs = x0 + (np.arange(w) + 0.5) * res  # vln's NavMap::cell_center
    zs = z0 + (np.arange(h) + 0.5) * res
    gx, gz = np.meshgrid(xs, zs)
    pts = np.stack([gx.ravel(), np.full(gx.size, y), gz.ravel()], axis=1)
    free = backend.is_navigable(pts, max_y_delta).reshape(h, w)
    return keep_largest(free)


def navigable_xz(cells, x0, z0, res, x, z):
    """vln's NavMap::is_navigable_xz."""
    h, w = cells.shape
    c, r = math.floor((x - x0) / res), math.floor((z - z0) / res)
    return 0 <= c < w and 0 <= r < h and bool(cells[r, c])


def lattice(cells, y, x0, z0, res, spacing):
    """vln's synth::rasterize::lattice, float for float: grid points k * spacing inside the
    map's extent whose cell is navigable, row-major (z, then x)."""
    h, w = cells.shape
    x1, z1 = x0 + w * res, z0 + h * res
    k0, k1 = math.ceil(x0 / spacing), math.floor(x1 / spacing)
    m0, m1 = math.ceil(z0 / spacing), math.floor(z1 / spacing)
    return [(k * spacing, y, m * spacing) for m in range(m0, m1 + 1) for k in range(k0, k1 + 1) if navigable_xz(cells, x0, z0, res, k * spacing, m * spacing)]


def nearest_floor(floors, y):
    return min(range(len(floors)), key=lambda i: abs(floors[i] - y))


def graph_from_connectivity(path, backend, floors):
    """R2R's connectivity file (Matterport3DSimulator connectivity/README.md: image_id, pose
    (4x4 row-major, z-up), included, unobstructed, height): included viewpoints, each at its
    camera position less its height above the floor, turned into Habitat's frame (x, z, -y) and
    snapped to the navmesh; an edge per unobstructed pair."""
    try:
        entries = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise RecordProblem(f"{path}: not a readable connectivity JSON ({e})")
    if not isinstance(entries, list):
        raise RecordProblem(f"{path}: a connectivity file is a JSON array of viewpoints")
    index, viewpoints = {}, []
    for j, e in enumerate(entries):
        try:
            if not e["included"]:
                continue
            pose, height = [float(v) for v in e["pose"]], float(e["height"])
            if len(pose) != 16 or len(e["unobstructed"]) != len(entries):
                raise ValueError("pose must have 16 numbers and unobstructed one flag per viewpoint")
            vp_id = str(e["image_id"])
        except (KeyError, TypeError, ValueError) as err:
            raise RecordProblem(f"{path}: viewpoint {j}: {err}")
        p = backend.snap_point(np.array([pose[3], pose[11] - height, -pose[7]]))
        if not np.all(np.isfinite(p)):
            raise RecordProblem(f"{path}: viewpoint {j} ({vp_id}) does not snap to the navmesh")
        index[j] = len(viewpoints)
        viewpoints.append({"id": vp_id, "position": [float(v) for v in p], "floor": nearest_floor(floors, float(p[1]))})
    edges = set()
    for j, e in enumerate(entries):
        if j not in index:
            continue
        for k, ok in enumerate(e["unobstructed"]):
            if ok and k in index and k != j:
                a, b = sorted((index[j], index[k]))
                edges.add((a, b))
    return {"viewpoints": viewpoints, "edges": [list(e) for e in sorted(edges)]}


def open_backend(args, profile):
    from habitat_backend import Backend, HabitatSimBackend
    if args.backend == "capture":
        from capture_backend import CaptureBackend
        b, version = CaptureBackend(args.scene, args.face_size, profile), None
    else:
        b = HabitatSimBackend(args.scene, profile, args.face_size, args.scene_dataset_config, args.gpu_device_id)
        version = b.version
    if not isinstance(b, Backend):
        raise RecordProblem(f"{b.name} does not implement every Backend call (scripts/habitat_backend.py)")
    return b, version


def record(args):
    profile = PROFILES[args.dataset]
    res, spacing, size = args.navmap_resolution, args.lattice_spacing, args.face_size
    if not (0 < res <= 0.05 and 0 < spacing <= 0.5 and 1 <= size <= 4096):
        raise RecordProblem("--navmap-resolution must be in (0, 0.05], --lattice-spacing in (0, 0.5], --face-size in 1..4096")
    out = Path(args.out)
    if (out / "recording.json").exists() and not args.overwrite:
        raise RecordProblem(f"{out}: already holds a recording (--overwrite replaces it)")
    t0 = time.time()
    backend, version = open_backend(args, profile)
    radius, height = backend.navmesh_agent()
    if abs(radius - profile["agent_radius"]) > 1e-6:
        raise RecordProblem(f"{args.scene}: the navmesh is eroded by {radius} m, the {args.dataset} agent's radius is {profile['agent_radius']} m")
    floors = find_floors(backend, args.min_floor_area, profile["agent_height"])
    if not floors:
        raise RecordProblem(f"{args.scene}: no navmesh island of at least {args.min_floor_area} m² (no floor)")
    lo, hi = backend.navmesh_bounds()
    x0, w = grid_of(lo[0], hi[0], res)
    z0, h = grid_of(lo[2], hi[2], res)
    if w > 20000 or h > 20000:
        raise RecordProblem(f"{args.scene}: a {w} x {h} map at {res} m is too large")
    (out / "observations").mkdir(parents=True, exist_ok=True)
    floor_recs, nodes = [], []
    for i, y in enumerate(floors):
        cells = navmap(backend, y, x0, z0, w, h, res, args.max_y_delta)
        if not cells.any():
            raise RecordProblem(f"{args.scene}: floor {i} at y = {y:.3f} has no navigable cell at its height")
        name = f"navmap_{i}.npy"
        np.save(out / name, cells.astype(np.uint8))
        floor_recs.append({"index": i, "y": y, "origin": [x0, z0], "width": w, "height": h, "navmap": name})
        for p in lattice(cells, y, x0, z0, res, spacing):
            # The base as the navmesh has it: y from snap_point when it stays in the cell.
            s = backend.snap_point(np.array(p))
            if np.all(np.isfinite(s)) and math.hypot(s[0] - p[0], s[2] - p[2]) < res:
                p = (p[0], float(s[1]), p[2])
            nodes.append({"position": list(p), "floor": i})
    t_nav = time.time()
    graph = graph_from_connectivity(args.connectivity, backend, floors) if args.connectivity else None
    for k, n in enumerate(nodes):
        rgb, depth = backend.cube_observations(np.array(n["position"]))
        if rgb.shape != (6, size, size, 3) or rgb.dtype != np.uint8 or depth.shape != (6, size, size) or depth.dtype != np.float32:
            raise RecordProblem(f"{backend.name}: node {k}: observations {rgb.shape} {rgb.dtype} / {depth.shape} {depth.dtype}, expected (6, {size}, {size}, 3) uint8 / (6, {size}, {size}) float32")
        np.save(out / "observations" / f"{k}.rgb.npy", rgb)
        np.save(out / "observations" / f"{k}.depth.npy", depth)
        if args.progress and (k + 1) % args.progress == 0:
            print(f"record_habitat: {k + 1} / {len(nodes)} nodes", file=sys.stderr)
    t_obs = time.time()
    rec = {
        "format": RECORDING_FORMAT,
        "version": RECORDING_VERSION,
        "scene_id": args.scene_id or Path(args.scene).name.split(".")[0],
        "source": "habitat",
        "generator": {
            "recorder": "scripts/record_habitat.py",
            "backend": backend.name,
            "habitat_sim_version": version,
            "scene": Path(args.scene).name,
            "connectivity": Path(args.connectivity).name if args.connectivity else None,
            "options": {"dataset": args.dataset, "navmap_resolution": res, "lattice_spacing": spacing, "face_size": size, "min_floor_area": args.min_floor_area, "max_y_delta": args.max_y_delta},
        },
        "profile": profile,
        "bounds_min": [float(v) for v in lo],
        "bounds_max": [float(v) for v in hi],
        "navmap_resolution": res,
        "floors": floor_recs,
        "graph": graph,
        "lattice": {"spacing": spacing, "grid_origin": [0.0, 0.0], "face_size": size, "nodes": nodes},
        "observations": "observations",
    }
    (out / "recording.json").write_text(json.dumps(rec, indent=1))
    print(
        f"record_habitat: {args.scene} -> {out}: {len(floors)} floor(s), {len(nodes)} lattice nodes, "
        f"{'%d viewpoints from the connectivity file' % len(graph['viewpoints']) if graph else 'graph left to vln (map rule)'}; "
        f"maps {t_nav - t0:.1f} s, observations {t_obs - t_nav:.1f} s ({len(nodes) / max(t_obs - t_nav, 1e-9):.1f} nodes/s)"
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", required=True, help="the scene for habitat-sim (.glb), or with --backend capture a vln capture (.mcap)")
    ap.add_argument("--out", required=True, help="the recording folder to write")
    ap.add_argument("--dataset", choices=sorted(PROFILES), default="r2r-ce", help="sensor and agent profile")
    ap.add_argument("--scene-id", help="the id episodes refer to (default: the scene file's name up to its first dot)")
    ap.add_argument("--connectivity", help="R2R connectivity JSON (<scan>_connectivity.json) for the navigation graph")
    ap.add_argument("--backend", choices=["habitat-sim", "capture"], default="habitat-sim")
    ap.add_argument("--navmap-resolution", type=float, default=0.05)
    ap.add_argument("--lattice-spacing", type=float, default=0.5)
    ap.add_argument("--face-size", type=int, default=256)
    ap.add_argument("--min-floor-area", type=float, default=2.0, help="smallest navmesh island that makes a floor, m²")
    ap.add_argument("--max-y-delta", type=float, default=0.5, help="is_navigable's height slack, m (habitat-sim's default)")
    ap.add_argument("--scene-dataset-config", help="habitat-sim scene_dataset_config_file (e.g. mp3d.scene_dataset_config.json)")
    ap.add_argument("--gpu-device-id", type=int, default=0)
    ap.add_argument("--progress", type=int, default=100, help="report every N nodes on stderr (0: never)")
    ap.add_argument("--overwrite", action="store_true")
    args = ap.parse_args(argv)
    try:
        record(args)
    except (RecordProblem, LookupError, ValueError, RuntimeError) as e:
        print(f"record_habitat: {e}", file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":
    sys.exit(main())
