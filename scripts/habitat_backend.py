"""The simulator calls scripts/record_habitat.py makes, behind one small interface.

`Backend` is every call the recorder needs; `HabitatSimBackend` answers them with habitat-sim
(written against habitat-sim 0.3.3, facebookresearch/habitat-sim commit 57ee4941, May 2026;
NEVER RUN: habitat-sim cannot be installed where this was written), and
scripts/capture_backend.py answers them from an existing vln scene capture, which is how the
recorder is tested. Each method names the habitat-sim call it maps to; the bindings are in
habitat-sim's src/esp/bindings/ShortestPathBindings.cpp (PathFinder), SensorBindings.cpp
(CameraSensorSpec) and src_python/habitat_sim/agent/agent.py (AgentState, set_state).

All coordinates are Habitat's world frame (metres, y up), as docs/format.md's conventions.
"""
from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np

FACES = ["front", "left", "back", "right", "up", "down"]
# Habitat SensorSpec.orientation (radians, applied rotateX, rotateY, rotateZ: Sensor.cpp)
# giving docs/format.md's camera-to-world rotation of each face.
FACE_ORIENTATIONS = {
    "front": [0.0, 0.0, 0.0],
    "left": [0.0, math.pi / 2, 0.0],
    "back": [0.0, math.pi, 0.0],
    "right": [0.0, -math.pi / 2, 0.0],
    "up": [math.pi / 2, 0.0, 0.0],
    "down": [-math.pi / 2, 0.0, 0.0],
}


@runtime_checkable
class Backend(Protocol):
    """What the recorder asks the simulator. Arrays are numpy."""

    name: str

    def navmesh_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) corners of the navmesh's bounding box: `pathfinder.get_bounds()`."""

    def navmesh_agent(self) -> tuple[float, float]:
        """(agent_radius, agent_height) the navmesh was built for:
        `pathfinder.nav_mesh_settings.agent_radius`, `.agent_height`."""

    def num_islands(self) -> int:
        """`pathfinder.num_islands`."""

    def island_area(self, island: int) -> float:
        """m² of navmesh polygons of one island: `pathfinder.island_area(island_index)`."""

    def island_vertices(self, island: int) -> np.ndarray:
        """(N, 3) vertices of the island's navmesh triangles:
        `pathfinder.build_navmesh_vertices(island_index)`."""

    def is_navigable(self, points: np.ndarray, max_y_delta: float) -> np.ndarray:
        """(N,) bool for (N, 3) points: `pathfinder.is_navigable(pt, max_y_delta)` each."""

    def snap_point(self, point: np.ndarray) -> np.ndarray:
        """Nearest navmesh point, NaN where there is none: `pathfinder.snap_point(point)`."""

    def cube_observations(self, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The six faces at an agent base position, in FACES order: (rgb (6, S, S, 3) uint8,
        z-depth (6, S, S) float32 metres, 0 = no surface). `agent.set_state(AgentState(position,
        identity rotation))` then `sim.get_sensor_observations()` with twelve CameraSensorSpecs
        (RGB and depth per face, 90 degree hfov, S x S, at sensor height, FACE_ORIENTATIONS)."""


class HabitatSimBackend:
    """habitat-sim 0.3.3. Never run against habitat-sim (it is not installable here): the calls
    follow its bindings, cited above, and the test backend checks the recorder that uses them."""

    name = "habitat-sim"

    def __init__(self, scene: str, profile: dict, face_size: int, scene_dataset_config: str | None = None, gpu_device_id: int = 0):
        try:
            import habitat_sim  # only here: the recorder and its test backend run without it
        except ImportError as e:
            raise RuntimeError(f"habitat-sim is not installed ({e}); install habitat-sim 0.3.3, or use --backend capture to test with a vln capture") from e
        self.version = habitat_sim.__version__

        self._hs = habitat_sim
        sim_cfg = habitat_sim.SimulatorConfiguration()
        sim_cfg.scene_id = scene
        if scene_dataset_config:
            sim_cfg.scene_dataset_config_file = scene_dataset_config
        sim_cfg.gpu_device_id = gpu_device_id
        sim_cfg.enable_physics = False
        specs = []
        for face in FACES:
            for kind, sensor_type in (("rgb", habitat_sim.SensorType.COLOR), ("depth", habitat_sim.SensorType.DEPTH)):
                spec = habitat_sim.CameraSensorSpec()
                spec.uuid = f"{kind}_{face}"
                spec.sensor_type = sensor_type
                spec.sensor_subtype = habitat_sim.SensorSubType.PINHOLE
                spec.resolution = [face_size, face_size]
                spec.hfov = 90.0
                spec.position = [0.0, float(profile["sensor_height"]), 0.0]
                spec.orientation = FACE_ORIENTATIONS[face]
                specs.append(spec)
        agent_cfg = habitat_sim.agent.AgentConfiguration(height=float(profile["agent_height"]), radius=float(profile["agent_radius"]), sensor_specifications=specs)
        self.sim = habitat_sim.Simulator(habitat_sim.Configuration(sim_cfg, [agent_cfg]))
        self.pf = self.sim.pathfinder
        if not self.pf.is_loaded:
            raise RuntimeError(f"{scene}: habitat-sim loaded no navmesh for it (a .navmesh beside the scene, or the dataset config's)")
        radius, height = self.navmesh_agent()
        # The map must be eroded by the profile's radius: rebuild the navmesh when the shipped
        # one was made for another agent (Simulator.recompute_navmesh, NavMeshSettings).
        if abs(radius - profile["agent_radius"]) > 1e-6 or abs(height - profile["agent_height"]) > 1e-6:
            settings = habitat_sim.NavMeshSettings()
            settings.set_defaults()
            settings.agent_radius = float(profile["agent_radius"])
            settings.agent_height = float(profile["agent_height"])
            if not self.sim.recompute_navmesh(self.pf, settings):
                raise RuntimeError(f"{scene}: recompute_navmesh failed for agent radius {profile['agent_radius']} m")
        self.agent = self.sim.get_agent(0)

    def navmesh_bounds(self):
        lo, hi = self.pf.get_bounds()
        return np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)

    def navmesh_agent(self):
        s = self.pf.nav_mesh_settings
        return float(s.agent_radius), float(s.agent_height)

    def num_islands(self):
        return int(self.pf.num_islands)

    def island_area(self, island):
        return float(self.pf.island_area(island))

    def island_vertices(self, island):
        return np.asarray(self.pf.build_navmesh_vertices(island), dtype=np.float64).reshape(-1, 3)

    def is_navigable(self, points, max_y_delta):
        return np.array([self.pf.is_navigable(p.astype(np.float32), max_y_delta) for p in np.asarray(points, dtype=np.float64)], dtype=bool)

    def snap_point(self, point):
        return np.asarray(self.pf.snap_point(np.asarray(point, dtype=np.float32)), dtype=np.float64)

    def cube_observations(self, position):
        # AgentState's default rotation is the identity quaternion (heading 0, facing -z).
        state = self._hs.AgentState(position=np.asarray(position, dtype=np.float32))
        self.agent.set_state(state, reset_sensors=True)
        obs = self.sim.get_sensor_observations()
        rgb = np.stack([np.asarray(obs[f"rgb_{f}"])[..., :3] for f in FACES]).astype(np.uint8)  # RGBA from habitat
        depth = np.stack([np.asarray(obs[f"depth_{f}"]).reshape(rgb.shape[1:3]) for f in FACES]).astype(np.float32)
        return rgb, depth

    def close(self):
        self.sim.close()
