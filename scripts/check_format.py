#!/usr/bin/env python3
"""Independent reader of vln's MCAP files, using only the PyPI packages `mcap`,
`mcap-protobuf-support` and Pillow (and the standard library): no project code. Reads every channel of
every file given (or found under a directory), decodes the images, and checks each field
docs/format.md promises. Exits non-zero with a message naming the file on the first problem.

    python scripts/check_format.py episodes/            # every .mcap below it
    python scripts/check_format.py --full-decode 0.1 episodes/scenes/synth_s00.r2r-ce.mcap   # a tenth decoded
"""
import argparse
import io
import json
import math
import sys
from pathlib import Path

from mcap.reader import make_reader
from PIL import Image
from mcap_protobuf.decoder import DecoderFactory

FACES = ["front", "left", "back", "right", "up", "down"]
PROFILE_FIELDS = {
    "name", "rgb_width", "rgb_height", "depth_width", "depth_height", "hfov_deg", "sensor_height",
    "min_depth", "max_depth", "depth_unit", "turn_angle_deg", "forward_step", "agent_radius",
    "agent_height", "allow_sliding",
}
LATTICE_T0, LATTICE_DT = 1_000_000_000, 100_000_000
VELOCITY_FIELDS = {"lin_vel_range", "ang_vel_range", "min_abs_lin_speed", "min_abs_ang_speed", "time_step"}


class FormatProblem(Exception):
    pass


def need(cond, where, what):
    if not cond:
        raise FormatProblem(f"{where}: {what}")


def png_decode(data, where, full):
    """An 8-bit RGB PNG's size (Pillow reads the header); with `full`, its pixels too."""
    need(len(data) >= 33 and data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR", where, "not a PNG")
    # bit depth and colour type from IHDR: Pillow opens a 16-bit RGB PNG as 8-bit "RGB" too
    need(data[24] == 8 and data[25] == 2, where, f"PNG is not rgb8 (depth {data[24]}, colour type {data[25]})")
    try:
        img = Image.open(io.BytesIO(data), formats=["PNG"])
        return img.width, img.height, (img.tobytes() if full else None)
    except (OSError, SyntaxError, ValueError) as e:  # what Pillow raises for a damaged PNG
        raise FormatProblem(f"{where}: PNG does not decode: {e}") from e


def read_all(path):
    """Every message of the file, decoded, grouped by topic; plus the summary."""
    by_topic = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        need(summary is not None, path, "no summary section")
        protobuf, decoders = DecoderFactory(), {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.message_encoding == "json":
                need(schema.encoding == "jsonschema", path, f"{channel.topic}: json channel without a jsonschema")
                json.loads(schema.data)  # the schema itself must parse
                decoded = json.loads(message.data)
            else:
                need(channel.message_encoding == "protobuf" and schema.encoding == "protobuf", path, f"{channel.topic}: encoding {channel.message_encoding}")
                if schema.id not in decoders:
                    decoders[schema.id] = protobuf.decoder_for(channel.message_encoding, schema)
                decoded = decoders[schema.id](message.data)
            by_topic.setdefault(channel.topic, []).append((message.log_time, schema.name, decoded))
    return header, summary, by_topic


def check_point(p, where):
    need(isinstance(p, list) and len(p) == 3 and all(isinstance(v, (int, float)) and math.isfinite(v) for v in p), where, f"not a finite [x, y, z]: {p}")


def check_capture(path, header, summary, topics, full_fraction):
    need(header.profile == "vln-scene-capture", path, f"header profile {header.profile!r}")
    for t in ["/scene/metadata", "/scene/navmap", "/scene/nav_graph", "/scene/lattice", "/lattice/pose"] + [
        f"/lattice/{k}/{f}" for k in ("rgb", "depth") for f in FACES
    ]:
        need(t in topics, path, f"missing channel {t}")
    (_, _, meta), = topics["/scene/metadata"]
    for k in ["format_version", "scene_id", "source", "generator", "floors", "bounds_min", "bounds_max", "profile", "navmap_resolution", "navmap_agent_radius"]:
        need(k in meta, path, f"/scene/metadata lacks {k}")
    need(meta["format_version"] == 1, path, "format_version != 1")
    need(PROFILE_FIELDS <= set(meta["profile"]), path, f"profile lacks {PROFILE_FIELDS - set(meta['profile'])}")
    need(meta["navmap_resolution"] <= 0.05, path, "navigability map coarser than 5 cm")
    need(abs(meta["navmap_agent_radius"] - meta["profile"]["agent_radius"]) < 1e-9, path, "map eroded by a radius other than the agent's")
    grids = topics["/scene/navmap"]
    need(len(grids) == len(meta["floors"]), path, "one navmap per floor")
    for (_, schema, g) in grids:
        need(schema == "foxglove.Grid", path, f"navmap schema {schema}")
        need(g.fields[0].name == "navigable" and g.cell_stride == 1 and g.row_stride == g.column_count, path, "navmap layout")
        need(abs(g.cell_size.x - meta["navmap_resolution"]) < 1e-12, path, "navmap cell size")
        need(len(g.data) % g.column_count == 0 and set(g.data) <= {0, 1}, path, "navmap cells must be 0/1")
        need(sum(g.data) > 0, path, "navmap has no navigable cell")
    (_, _, graph), = topics["/scene/nav_graph"]
    for vp in graph["viewpoints"]:
        need({"id", "position", "floor"} <= set(vp), path, "viewpoint fields")
        check_point(vp["position"], f"{path}: viewpoint {vp['id']}")
    for a, b in graph["edges"]:
        need(0 <= a < b < len(graph["viewpoints"]), path, f"edge [{a}, {b}]")
    (_, _, lattice), = topics["/scene/lattice"]
    need(0 < lattice["spacing"] <= 0.5, path, "lattice spacing must be in (0, 0.5]")
    size = lattice["face_size"]
    nodes = lattice["nodes"]
    need(len(nodes) > 0, path, "empty lattice")
    poses = topics["/lattice/pose"]
    need(len(poses) == len(nodes), path, f"{len(poses)} lattice poses for {len(nodes)} nodes")
    times = sorted(t for t, _, _ in poses)
    need(times == [LATTICE_T0 + k * LATTICE_DT for k in range(len(nodes))], path, "lattice log times are not 1e9 + k * 1e8")
    for k, (t, _, p) in enumerate(sorted(poses, key=lambda x: x[0])):
        q = p.pose.position
        need(abs(q.x - nodes[k]["position"][0]) < 1e-9 and abs(q.z - nodes[k]["position"][2]) < 1e-9, path, f"lattice pose {k} differs from /scene/lattice")
    # One chunk per node: exactly one chunk covers each node's time, and only that time.
    node_chunks = [c for c in summary.chunk_indexes if c.message_start_time >= LATTICE_T0]
    need(len(node_chunks) == len(nodes), path, f"{len(node_chunks)} node chunks for {len(nodes)} nodes")
    need(all(c.message_start_time == c.message_end_time for c in node_chunks), path, "a node chunk spans several nodes")
    every = max(1, round(1 / full_fraction)) if full_fraction > 0 else None
    for face in FACES:
        rgbs = topics[f"/lattice/rgb/{face}"]
        depths = topics[f"/lattice/depth/{face}"]
        need(len(rgbs) == len(nodes) and len(depths) == len(nodes), path, f"face {face}: one image per node")
        for i, (t, schema, img) in enumerate(rgbs):
            where = f"{path}: /lattice/rgb/{face} at {t}"
            need(schema == "foxglove.CompressedImage" and img.format == "png", where, "not a PNG CompressedImage")
            w, h, pixels = png_decode(img.data, where, every is not None and i % every == 0)
            need((w, h) == (size, size), where, f"{w}x{h}, expected {size}x{size}")
            if pixels is not None:
                need(len(pixels) == size * size * 3, where, "decoded size")
        for t, schema, img in depths:
            where = f"{path}: /lattice/depth/{face} at {t}"
            need(schema == "foxglove.RawImage" and img.encoding == "16UC1", where, "not a 16UC1 RawImage")
            need(img.width == size and img.height == size and img.step == 2 * size and len(img.data) == 2 * size * size, where, "depth size")
    return f"capture {meta['scene_id']} ({meta['profile']['name']}): {len(nodes)} nodes, {len(graph['viewpoints'])} viewpoints"


def check_action_space(space, where):
    """Absent: discrete actions. Else habitat-lab's VelocityAction settings (format.md)."""
    if space is None:
        return
    need(isinstance(space, dict) and space.get("type") == "velocity", where, f"type must be \"velocity\" (absent for discrete): {space!r}")
    need(set(space) == VELOCITY_FIELDS | {"type"}, where, f"fields {sorted(set(space) ^ (VELOCITY_FIELDS | {'type'}))} differ from {sorted(VELOCITY_FIELDS)}")
    for k in ("lin_vel_range", "ang_vel_range"):
        lo, hi = space[k]
        need(math.isfinite(lo) and math.isfinite(hi) and lo < hi, where, f"{k} must be [low, high] with low < high")
    need(0 <= space["min_abs_lin_speed"] < max(abs(v) for v in space["lin_vel_range"]), where, "min_abs_lin_speed")
    need(0 <= space["min_abs_ang_speed"] < max(abs(v) for v in space["ang_vel_range"]), where, "min_abs_ang_speed")
    need(0 < space["time_step"] <= 10, where, "time_step must be in (0, 10] s")


def check_episodes(path, header, topics):
    need(header.profile == "vln-episodes", path, f"header profile {header.profile!r}")
    for t in ["/dataset/info", "/episode", "/episode/start", "/episode/goal", "/episode/reference_path", "/episode/locations"]:
        need(t in topics, path, f"missing channel {t}")
    (_, _, info), = topics["/dataset/info"]
    for k in ["format_version", "dataset", "split", "profile", "scenes", "languages", "episode_count", "source"]:
        need(k in info, path, f"/dataset/info lacks {k}")
    need(PROFILE_FIELDS <= set(info["profile"]), path, "profile fields")
    check_action_space(info.get("action_space"), f"{path}: /dataset/info action_space")
    eps = topics["/episode"]
    need(len(eps) == info["episode_count"], path, "episode_count")
    ids = set()
    for t, _, ep in eps:
        where = f"{path}: episode {ep.get('episode_id')}"
        for k in ["episode_id", "trajectory_id", "scene_id", "start_position", "start_rotation", "goals", "reference_path", "locations", "info", "instruction", "landmarks"]:
            need(k in ep, where, f"lacks {k}")
        need(ep["episode_id"] not in ids, where, "duplicate episode_id")
        ids.add(ep["episode_id"])
        check_point(ep["start_position"], where)
        need(len(ep["start_rotation"]) == 4 and abs(math.sqrt(sum(v * v for v in ep["start_rotation"])) - 1) < 1e-6, where, "start_rotation not a unit quaternion")
        need(len(ep["goals"]) >= 1 and all({"position", "radius"} <= set(g) for g in ep["goals"]), where, "goals")
        for p in ep["reference_path"] + ep["locations"]:
            check_point(p, where)
        need(ep["info"]["geodesic_distance"] > 0, where, "geodesic_distance")
        ins = ep["instruction"]
        need({"instruction_text", "instruction_id", "language"} <= set(ins) and ins["instruction_text"], where, "instruction")
        need(ins["language"] in info["languages"], where, "language not listed in /dataset/info")
        need(3 <= len(ep["landmarks"]) <= 8, where, f"{len(ep['landmarks'])} landmarks (3 to 8)")
        for lm in ep["landmarks"]:
            need(len(lm["co_occurring"]) == 5, where, f"landmark {lm['name']} has {len(lm['co_occurring'])} co-occurring")
    for topic in ["/episode/start", "/episode/goal", "/episode/reference_path", "/episode/locations"]:
        need(len(topics[topic]) == len(eps), path, f"{topic}: one message per episode")
    for (t, _, ep), (t2, _, path_msg) in zip(sorted(eps, key=lambda x: x[0]), sorted(topics["/episode/locations"], key=lambda x: x[0])):
        need(t == t2 and len(path_msg.poses) == len(ep["locations"]), path, f"episode {ep['episode_id']}: locations poses")
    space = info.get("action_space")
    actions = "discrete" if space is None else f"velocity, time step {space['time_step']:.4f} s"
    return f"episodes {info['dataset']}/{info['split']}: {len(eps)} episodes, languages {info['languages']}, {actions} actions"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+", type=Path)
    ap.add_argument("--full-decode", type=float, default=1.0, help="fraction of PNG images to decode completely (Pillow: every one by default; the others only have their header read)")
    args = ap.parse_args()
    files = []
    for p in args.paths:
        files += sorted(p.rglob("*.mcap")) if p.is_dir() else [p]
    if not files:
        print("check_format: no .mcap files", file=sys.stderr)
        return 2
    try:
        for f in files:
            header, summary, topics = read_all(f)
            if header.profile == "vln-scene-capture":
                print(check_capture(f, header, summary, topics, args.full_decode))
            else:
                print(check_episodes(f, header, topics))
    except FormatProblem as e:
        print(f"check_format: {e}", file=sys.stderr)
        return 1
    except Exception as e:  # a reader error is a format problem too, with the file named
        print(f"check_format: {f}: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    print(f"check_format: {len(files)} files ok")
    return 0


if __name__ == "__main__":
    sys.exit(main())
