#!/usr/bin/env python3
"""Check that Foxglove can read vln's MCAP files (run exports of `vln export foxglove`, and scene
captures), with the PyPI packages `mcap`, `mcap-protobuf-support` and
`foxglove-schemas-protobuf` only: no project code.

Every message is decoded against its channel's schema (protobuf through mcap-protobuf-support's
DecoderFactory, JSON with its jsonschema's required keys checked). Every protobuf schema must be
a Foxglove schema that matches, field by field, the one `foxglove-schemas-protobuf` ships, and
each message must decode to the same bytes with that package's class. The frame tree is built
from the foxglove.FrameTransforms messages: every child has one parent, there is one root, and
every frame a message names (images, calibrations, poses, scene entities) is in the tree. Every
image has a calibration of its frame and size. Prints the messages per topic and the frame tree;
exits 1 on the first file with a problem (naming it), 0 when every file passes.

    python scripts/check_foxglove.py runs/fild_r2r-.../foxglove.mcap
    python scripts/check_foxglove.py --summary-json out.json episodes/scenes/synth_s00.r2r-ce.mcap
"""
import argparse
import importlib
import json
import math
import struct
import sys
from collections import Counter, defaultdict
from pathlib import Path

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


class Problem(Exception):
    pass


def need(cond, where, what):
    if not cond:
        raise Problem(f"{where}: {what}")


def package_class(name):
    """The foxglove-schemas-protobuf class of `foxglove.X`."""
    short = name.split(".", 1)[1]
    module = importlib.import_module(f"foxglove_schemas_protobuf.{short}_pb2")
    return getattr(module, short)


def field_signature(desc, seen=None):
    """(name, number, type, label, message type) of every field, nested messages included."""
    seen = set() if seen is None else seen
    if desc.full_name in seen:
        return []
    seen.add(desc.full_name)
    out = []
    for f in desc.fields:
        sub = f.message_type.full_name if f.message_type else (f.enum_type.full_name if f.enum_type else "")
        # `label` is deprecated in newer protobuf releases; `is_repeated` replaces it.
        repeated = f.is_repeated if hasattr(f, "is_repeated") else f.label == f.LABEL_REPEATED
        out.append((desc.full_name, f.name, f.number, f.type, repeated, sub))
        if f.message_type:
            out += field_signature(f.message_type, seen)
        if f.enum_type:
            out.append((f.enum_type.full_name, tuple((v.name, v.number) for v in f.enum_type.values)))
    return out


def file_descriptor_class(schema):
    """The message class the MCAP schema itself describes (its FileDescriptorSet)."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def unknown_fields(msg, path=""):
    """Paths of the (sub)messages holding fields their schema does not know."""
    from google.protobuf import unknown_fields as uf

    out = [path or "<message>"] if len(uf.UnknownFieldSet(msg)) else []
    for f, v in msg.ListFields():
        if f.message_type is None:
            continue
        items = v if (f.is_repeated if hasattr(f, "is_repeated") else f.label == f.LABEL_REPEATED) else [v]
        for i, m in enumerate(items):
            out += unknown_fields(m, f"{path}.{f.name}[{i}]")
    return out


def png_size(data):
    if data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR":
        return None
    return struct.unpack(">II", data[16:24])


class FileCheck:
    def __init__(self, path):
        self.path = path
        self.counts = Counter()
        self.schemas = {}
        self.parents = {}  # child -> parent
        self.edge_counts = Counter()
        self.first_transform = {}
        self.frames_used = defaultdict(set)  # frame -> topics naming it
        self.calibrations = {}  # frame -> (width, height)
        self.images = defaultdict(set)  # frame -> {(width, height)}
        self.profile = ""

    def where(self, topic, t):
        return f"{self.path}: {topic} at {t}"

    def transform(self, tf, where):
        parent, child = tf.parent_frame_id, tf.child_frame_id
        need(parent and child and parent != child, where, f"transform {parent!r} -> {child!r}")
        q = tf.rotation
        norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
        need(abs(norm - 1) < 1e-6, where, f"rotation {parent} -> {child} is not a unit quaternion (norm {norm})")
        v = tf.translation
        need(all(math.isfinite(x) for x in (v.x, v.y, v.z)), where, "translation is not finite")
        if child in self.parents:
            need(self.parents[child] == parent, where, f"frame {child} has two parents: {self.parents[child]} and {parent}")
        self.parents[child] = parent
        self.edge_counts[(parent, child)] += 1
        self.first_transform.setdefault((parent, child), ([v.x, v.y, v.z], [q.x, q.y, q.z, q.w]))

    def message(self, topic, schema_name, t, msg):
        where = self.where(topic, t)
        if schema_name == "foxglove.FrameTransforms":
            for tf in msg.transforms:
                self.transform(tf, where)
        elif schema_name == "foxglove.FrameTransform":
            self.transform(msg, where)
        elif schema_name == "foxglove.CameraCalibration":
            need(len(msg.K) == 9 and msg.K[0] > 0 and len(msg.P) == 12, where, "calibration K/P")
            self.calibrations[msg.frame_id] = (msg.width, msg.height)
            self.frames_used[msg.frame_id].add(topic)
        elif schema_name == "foxglove.CompressedImage":
            size = png_size(msg.data) if msg.format == "png" else None
            need(size is not None, where, f"image format {msg.format!r} is not a PNG")
            self.images[msg.frame_id].add(size)
            self.frames_used[msg.frame_id].add(topic)
        elif schema_name == "foxglove.RawImage":
            need(len(msg.data) == msg.step * msg.height, where, "raw image data size")
            self.images[msg.frame_id].add((msg.width, msg.height))
            self.frames_used[msg.frame_id].add(topic)
        elif schema_name == "foxglove.SceneUpdate":
            for e in msg.entities:
                self.frames_used[e.frame_id].add(topic)
        elif hasattr(msg, "frame_id") and not isinstance(msg, dict):
            self.frames_used[msg.frame_id].add(topic)

    def run(self):
        factory = DecoderFactory()
        decoders, classes, checked_schemas = {}, {}, set()
        with open(self.path, "rb") as f:
            reader = make_reader(f)
            self.profile = reader.get_header().profile
            need(reader.get_summary() is not None, self.path, "no summary section")
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                where = self.where(channel.topic, message.log_time)
                if channel.message_encoding == "json":
                    need(schema.encoding == "jsonschema", where, "json channel without a jsonschema")
                    js = json.loads(schema.data)
                    value = json.loads(message.data)
                    for k in js.get("required", []):
                        need(k in value, where, f"required key {k!r} missing")
                    self.schemas[channel.topic] = schema.name
                    self.counts[channel.topic] += 1
                    continue
                need(channel.message_encoding == "protobuf" and schema.encoding == "protobuf", where, f"encoding {channel.message_encoding}/{schema.encoding}")
                need(schema.name.startswith("foxglove."), where, f"schema {schema.name} is not a Foxglove schema")
                if schema.id not in decoders:
                    decoders[schema.id] = factory.decoder_for(channel.message_encoding, schema)
                    cls = package_class(schema.name)
                    classes[schema.id] = cls
                    if schema.name not in checked_schemas:
                        ours = field_signature(file_descriptor_class(schema).DESCRIPTOR)
                        theirs = field_signature(cls.DESCRIPTOR)
                        need(ours == theirs, where, f"schema {schema.name} differs from foxglove-schemas-protobuf's: {sorted(set(ours) ^ set(theirs))}")
                        checked_schemas.add(schema.name)
                msg = decoders[schema.id](message.data)
                pkg = classes[schema.id].FromString(message.data)
                need(pkg.SerializeToString(deterministic=True) == msg.SerializeToString(deterministic=True), where, "decodes differently with foxglove-schemas-protobuf")
                unknown = unknown_fields(pkg)
                need(not unknown, where, f"fields foxglove-schemas-protobuf does not know in {unknown[:3]}")
                self.schemas[channel.topic] = schema.name
                self.counts[channel.topic] += 1
                self.message(channel.topic, schema.name, message.log_time, msg)
        self.check_tree()

    def roots(self):
        frames = set(self.parents) | set(self.parents.values())
        return sorted(f for f in frames if f not in self.parents)

    def check_tree(self):
        if not self.parents:
            need(not self.frames_used, self.path, "messages name frames but there is no FrameTransform")
            return
        roots = self.roots()
        need(len(roots) == 1, self.path, f"the frame tree has {len(roots)} roots: {roots} (not connected)")
        for child in self.parents:
            seen, f = set(), child
            while f in self.parents:
                need(f not in seen, self.path, f"frame cycle through {f}")
                seen.add(f)
                f = self.parents[f]
        known = set(self.parents) | set(roots)
        for frame, topics in sorted(self.frames_used.items()):
            need(frame in known, self.path, f"frame {frame!r} (on {sorted(topics)}) is not in the frame tree")
        for frame, sizes in sorted(self.images.items()):
            need(frame in self.calibrations, self.path, f"images on frame {frame} have no calibration")
            need(sizes == {self.calibrations[frame]}, self.path, f"images on frame {frame} are {sorted(sizes)}, its calibration {self.calibrations[frame]}")

    def tree_lines(self):
        children = defaultdict(list)
        for c, p in self.parents.items():
            children[p].append(c)
        lines = []

        def fmt(v):
            return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"

        def walk(frame, prefix, last, depth):
            label = frame
            if frame in self.parents:
                edge = (self.parents[frame], frame)
                t, q = self.first_transform[edge]
                n = self.edge_counts[edge]
                label += f"  ({n} transform{'s' if n != 1 else ''}; first: t {fmt(t)}, q {fmt(q)})"
            lines.append(prefix + ("" if depth == 0 else ("`- " if last else "|- ")) + label)
            kids = sorted(children[frame])
            for i, k in enumerate(kids):
                walk(k, prefix + ("" if depth == 0 else ("   " if last else "|  ")), i == len(kids) - 1, depth + 1)

        for r in self.roots():
            walk(r, "", True, 0)
        return lines

    def summary(self):
        return {
            "path": str(self.path),
            "profile": self.profile,
            "messages": sum(self.counts.values()),
            "topics": {t: {"schema": self.schemas[t], "messages": n} for t, n in sorted(self.counts.items())},
            "frames": {c: p for c, p in sorted(self.parents.items())},
            "transforms": {f"{p} -> {c}": n for (p, c), n in sorted(self.edge_counts.items())},
            "roots": self.roots(),
            "calibrated_frames": sorted(self.calibrations),
        }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+", type=Path)
    ap.add_argument("--summary-json", type=Path, help="write what was found (topics, counts, frame tree) as JSON")
    args = ap.parse_args()
    summaries = []
    for path in args.paths:
        check = FileCheck(path)
        try:
            check.run()
        except Problem as e:
            print(f"check_foxglove: {e}", file=sys.stderr)
            return 1
        except Exception as e:  # a reader or decoder error is a problem of the file too
            print(f"check_foxglove: {path}: {type(e).__name__}: {e}", file=sys.stderr)
            return 1
        s = check.summary()
        summaries.append(s)
        print(f"{path}: profile {s['profile']}, {s['messages']} messages on {len(s['topics'])} topics, every one decoded")
        width = max(len(t) for t in s["topics"])
        for topic, v in s["topics"].items():
            print(f"  {topic:<{width}}  {v['schema']:<26} {v['messages']:>8}")
        print("frame tree:")
        for line in check.tree_lines():
            print("  " + line)
        print(f"calibrated camera frames: {len(s['calibrated_frames'])}; every image has its frame's calibration")
    if args.summary_json:
        args.summary_json.write_text(json.dumps(summaries if len(summaries) > 1 else summaries[0], indent=1) + "\n")
    print(f"check_foxglove: {len(summaries)} files ok")
    return 0


if __name__ == "__main__":
    sys.exit(main())
