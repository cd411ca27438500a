"""A test backend for scripts/record_habitat.py: answers the `habitat_backend.Backend` calls
from an existing vln scene capture instead of habitat-sim, so the recorder can be run end to
end where habitat-sim is not installed (tests/integration/record.rs).

The capture is read with scripts/check_format.py's reader (the `mcap` packages only, no vln
code). Its navigability maps stand in for the navmesh: a point is navigable when it is within
`max_y_delta` of a floor and the map cell containing it is free; the islands are the maps'
4-connected components; the navmesh "vertices" are the free cell centres, so the bounds are
the box of the first and last cell centres. Observations are the capture's cube faces at the
lattice node at the asked position; a position with no node is an error, which is how a
recorder lattice that differs from vln's is caught. The recorder draws every floor on one
grid over the bounds, so a capture reproduces bit for bit when its floors share one grid (all
of vln's single-floor captures).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from check_format import LATTICE_DT, LATTICE_T0, png_decode, read_all  # noqa: E402
from habitat_backend import FACES  # noqa: E402
from record_habitat import components  # noqa: E402


class CaptureBackend:
    name = "vln-capture (test backend)"

    def __init__(self, capture: str, face_size: int, profile: dict):
        self.path = capture
        _, _, topics = read_all(capture)
        (_, _, self.meta), = topics["/scene/metadata"]
        (_, _, self.lattice), = topics["/scene/lattice"]
        if self.lattice["face_size"] != face_size:
            raise ValueError(f"{capture}: its faces are {self.lattice['face_size']} px; this backend cannot render {face_size} px (pass --face-size {self.lattice['face_size']})")
        if self.meta["profile"] != profile:
            raise ValueError(f"{capture}: recorded with profile {self.meta['profile']['name']} {self.meta['profile']}, not the one asked for {profile}")
        self.res = self.meta["navmap_resolution"]
        self.maps = []  # (floor y, x0, z0, cells[h, w] bool)
        for (_, _, g), floor in zip(topics["/scene/navmap"], self.meta["floors"]):
            w = g.column_count
            cells = np.frombuffer(g.data, dtype=np.uint8).reshape(-1, w).astype(bool)
            self.maps.append((floor["y"], g.pose.position.x, g.pose.position.z, cells))
        self.islands = []  # (map index, (rows, cols))
        for m, (_, _, _, cells) in enumerate(self.maps):
            for comp in components(cells):
                self.islands.append((m, comp))
        self.node_of = {_key(n["position"]): k for k, n in enumerate(self.lattice["nodes"])}
        self.images = {t: {log: img for log, _, img in topics[t]} for t in topics if t.startswith("/lattice/rgb/") or t.startswith("/lattice/depth/")}
        self.views = 0

    # --- the Backend calls -------------------------------------------------------------
    def navmesh_bounds(self):
        r = self.res
        los, his = [], []
        for y, x0, z0, cells in self.maps:
            h, w = cells.shape
            los.append([x0 + 0.5 * r, y, z0 + 0.5 * r])
            his.append([x0 + (w - 0.5) * r, y, z0 + (h - 0.5) * r])
        return np.min(np.array(los), axis=0), np.max(np.array(his), axis=0)

    def navmesh_agent(self):
        return float(self.meta["navmap_agent_radius"]), float(self.meta["profile"]["agent_height"])

    def num_islands(self):
        return len(self.islands)

    def island_area(self, island):
        return len(self.islands[island][1][0]) * self.res * self.res

    def island_vertices(self, island):
        m, (rows, cols) = self.islands[island]
        y, x0, z0, _ = self.maps[m]
        return np.stack([x0 + (cols + 0.5) * self.res, np.full(len(rows), y), z0 + (rows + 0.5) * self.res], axis=1)

    def is_navigable(self, points, max_y_delta):
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.zeros(len(p), dtype=bool)
        for y, x0, z0, cells in self.maps:
            out |= (np.abs(p[:, 1] - y) <= max_y_delta) & _free(cells, x0, z0, self.res, p[:, 0], p[:, 2])
        return out

    def snap_point(self, point):
        x, y, z = (float(v) for v in point)
        for fy, x0, z0, cells in sorted(self.maps, key=lambda m: abs(m[0] - y)):
            if _free(cells, x0, z0, self.res, np.array([x]), np.array([z]))[0]:
                return np.array([x, fy, z])
            rows, cols = np.nonzero(cells)
            if len(rows):
                cx, cz = x0 + (cols + 0.5) * self.res, z0 + (rows + 0.5) * self.res
                i = int(np.argmin((cx - x) ** 2 + (cz - z) ** 2))
                return np.array([cx[i], fy, cz[i]])
        return np.full(3, np.nan)

    def cube_observations(self, position):
        k = self.node_of.get(_key(position))
        if k is None:
            raise LookupError(f"{self.path}: no lattice node at {list(position)}: the recorder asked for a view where the capture has none (its lattice differs from vln's)")
        t = LATTICE_T0 + k * LATTICE_DT
        s = self.lattice["face_size"]
        rgb = np.zeros((6, s, s, 3), dtype=np.uint8)
        depth = np.zeros((6, s, s), dtype=np.float32)
        for i, face in enumerate(FACES):
            rgb[i] = png_rgb8(self.images[f"/lattice/rgb/{face}"][t].data, s, f"{self.path}: /lattice/rgb/{face} at {t}")
            mm = np.frombuffer(self.images[f"/lattice/depth/{face}"][t].data, dtype="<u2").reshape(s, s)
            depth[i] = (mm.astype(np.float64) / 1000.0).astype(np.float32)  # 0 stays 0: no surface
        self.views += 1
        return rgb, depth


def _key(p):
    return tuple(round(float(v) * 1e6) for v in p)


def _free(cells, x0, z0, res, x, z):
    """vln's NavMap::is_navigable_xz: the cell containing (x, z) is free."""
    h, w = cells.shape
    c = np.floor((x - x0) / res)
    r = np.floor((z - z0) / res)
    inside = (c >= 0) & (r >= 0) & (c < w) & (r < h)
    out = np.zeros(len(x), dtype=bool)
    out[inside] = cells[r[inside].astype(int), c[inside].astype(int)]
    return out


def png_rgb8(data, size, where):
    """An rgb8 PNG of size x size as (size, size, 3) uint8, decoded as the reader decodes it."""
    w, h, pixels = png_decode(data, where, True)
    if (w, h) != (size, size):
        raise ValueError(f"{where}: {w}x{h}, expected {size}x{size}")
    return np.frombuffer(pixels, dtype=np.uint8).reshape(size, size, 3)
