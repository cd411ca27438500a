"""Tiny shards in exactly the docs/training.md format: random but shape-correct, and internally
consistent (episodes, tokens, graph entries, labels and the composition matrix follow ETPNav's
map rules as src/maps/topo.rs applies them). For the tests and `train_models.py --smoke`.

    .venv-torch/bin/python -m vlntrain.fake_data --out DIR [--seed 0]     (from scripts/)

Writes DIR/views/{bundled,train}-0000, DIR/waypoints/{bundled,train}-0000 and DIR/steps/ shards
of r2r-ce-train rounds 0 and 1, rxr-ce-train and r2r-ce-bundledtrain round 0, r2r-ce-val_seen
rounds 0 and 1 and r2r-ce-val_unseen (round-0 step shards with FILD-Nav's waypoint features).
The views are drawn from their class maps (each object class painted in a fixed colour, as
the renderer paints the palette), so the encoders have something to learn even here.
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np
from safetensors.numpy import save_file

HERE = Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:
    sys.path.insert(0, str(HERE.parent))
import models_vocab as V  # noqa: E402

from .data import FORMATS  # noqa: E402

ROOMS = ["bedroom", "kitchen", "living room", "bathroom", "hallway", "office", "dining room"]


def _save(path, tensors, meta):
    path.parent.mkdir(parents=True, exist_ok=True)
    save_file({k: np.ascontiguousarray(v) for k, v in tensors.items()}, str(path),
              metadata={k: (v if isinstance(v, str) else json.dumps(v)) for k, v in meta.items()})


def _targets(rng, P):
    t = np.zeros((P, 120, 12), np.uint8)
    for p in range(P):
        for _ in range(rng.integers(1, 5)):
            t[p, rng.integers(0, 120), rng.integers(0, 12)] = 1
    return t


def views_shard(rng, P):
    classes, colours = V.CLASSES, list(V.COLOURS)
    ccol = V.class_colours()
    C, K = len(classes), len(colours)
    cls = np.zeros((P, 12, 14, 14), np.int64)
    col = np.zeros((P, 12, 14, 14), np.int64)
    room = rng.integers(0, len(ROOMS), (P, 12, 14, 14))
    for p in range(P):
        for v in range(12):
            for _ in range(rng.integers(0, 4)):  # a few object blobs per view
                c, k = rng.integers(1, C + 1), rng.integers(1, K + 1)
                y, x = rng.integers(0, 12, 2)
                h, w = rng.integers(2, 6, 2)
                cls[p, v, y:y + h, x:x + w] = c
                col[p, v, y:y + h, x:x + w] = k
    cls[:, :, :2] = 255  # "nothing" above the ceiling line, structure (0) elsewhere
    up = lambda x: x.repeat(4, -1).repeat(4, -2)  # noqa: E731 - 14 -> 56
    class_map, colour_map = up(cls).astype(np.uint8), up(np.where(cls == 255, 0, col)).astype(np.uint8)
    room_map = up(np.where(cls == 255, 255, room)).astype(np.uint8)
    pal = np.array([(0.6, 0.6, 0.6)] + [ccol[c] for c in classes] + [(0, 0, 0)] * (256 - C - 1), np.float32)
    tint = np.array([(1, 1, 1)] + [V.COLOURS[k] for k in colours] + [(1, 1, 1)] * (256 - K - 1), np.float32)
    img = pal[class_map] * (0.5 + 0.5 * tint[colour_map])  # (P,12,56,56,3)
    img = img.repeat(4, 2).repeat(4, 3) + rng.normal(0, 0.03, (P, 12, 224, 224, 3))
    rgb = np.clip(img * 255, 0, 255).astype(np.uint8)
    depth = np.clip(rng.normal(3000, 1500, (P, 12, 16, 16)), 0, 12000).repeat(16, 2).repeat(16, 3).astype(np.uint16)
    free = np.clip(rng.gamma(2.0, 1.5, (P, 12, 16)), 0, 10).astype(np.float16)
    t = {"rgb": rgb, "depth": depth, "class_map": class_map, "colour_map": colour_map, "room_map": room_map,
         "room": rng.integers(0, len(ROOMS), P).astype(np.uint8), "free": free, "wp_target": _targets(rng, P),
         "profile": rng.integers(0, 2, P).astype(np.uint8)}
    meta = {"format": FORMATS["views"], "classes": classes, "colours": colours, "rooms": ROOMS,
            "scenes": [f"train_{p % 3:03d}" for p in range(P)], "nodes": [int(x) for x in rng.integers(0, 50, P)],
            "headings": [float(x) for x in rng.uniform(-np.pi, np.pi, P)]}
    return t, meta


def waypoints_shard(rng, P, landmark=False):
    t = {"depth_features": np.abs(rng.normal(0, 1, (P, 12, 128, 4, 4))).astype(np.float16),
         "rgb_dino": rng.normal(0, 1, (P, 12, 768)).astype(np.float16),
         "wp_target": _targets(rng, P), "profile": rng.integers(0, 2, P).astype(np.uint8)}
    if landmark:
        t["landmark"] = (rng.normal(0, 0.05, (P, 12, 512))).astype(np.float16)
    return t, {"format": FORMATS["waypoints"]}


def _episode(rng, max_steps):
    """One episode's planning steps as ETPNav's map builds them: per step the tokens
    (candidates first, then the views without one), the entries (stop, visited nodes, live
    ghosts), the composition rows (entry, step, token, weight) and the oracle's label."""
    n = int(rng.integers(1, max_steps + 1))
    ghosts = []      # [{"rows": [(step, tok)], "id": int}]
    visited = []     # local step at which each visited node was visited
    tok_lens = []
    out = []
    for t in range(n):
        k = int(rng.integers(1, 5))
        cand = [int(v) for v in rng.integers(0, 12, k)]
        others = [j for j in range(12) if j not in set(cand)]
        views = cand + others
        types = [1] * k + [2] * len(others)
        angles = [float(rng.uniform(0, 2 * np.pi)) for _ in cand] + [(1 - j / 12) * 2 * np.pi for j in others]
        tok_lens.append(len(views))
        visited.append(t)
        for c in range(k):
            u = rng.random()
            if c > 0 and u < 0.1:
                continue  # localised on a visited node: an edge, no ghost
            if c > 0 and ghosts and u < 0.4:
                ghosts[int(rng.integers(0, len(ghosts)))]["rows"].append((t, c))
            else:
                ghosts.append({"rows": [(t, c)]})
        entries = 1 + len(visited) + len(ghosts)
        comp = []
        for i, vs in enumerate(visited):
            comp += [(1 + i, vs, l, 1.0 / tok_lens[vs]) for l in range(tok_lens[vs])]
        for gi, g in enumerate(ghosts):
            comp += [(1 + len(visited) + gi, st, tok, 1.0 / len(g["rows"])) for st, tok in g["rows"]]
        last = t == n - 1 or not ghosts
        label = 0 if last else 1 + len(visited) + int(rng.integers(0, len(ghosts)))
        step_ids = [0] + [vs + 1 for vs in visited] + [0] * len(ghosts)
        vis = [0] + [1] * len(visited) + [0] * len(ghosts)
        out.append({"views": views, "types": types, "angles": angles, "entries": entries, "comp": comp,
                    "label": label, "step_ids": step_ids, "visited": vis})
        if last:
            break
        ghosts.pop(label - 1 - len(visited))  # the chosen ghost is consumed; the agent goes there
    return out


def steps_shard(rng, E, vocab, specials, max_steps=5, max_len=24, waypoint_features=False):
    cls_id, sep_id, pad_id = specials
    eps = [_episode(rng, max_steps) for _ in range(E)]
    S = sum(len(e) for e in eps)
    L = max(len(s["views"]) for e in eps for s in e)
    N = max(s["entries"] for e in eps for s in e)
    T = max_len
    lens = rng.integers(4, T + 1, E)
    ids = np.full((E, T), pad_id, np.int32)
    for i, n in enumerate(lens):
        ids[i, 0], ids[i, n - 1] = cls_id, sep_id
        ids[i, 1:n - 1] = rng.integers(5, vocab, n - 2)
    t = {"instr_ids": ids, "instr_len": lens.astype(np.int32),
         "ep_steps": np.array([len(e) for e in eps], np.int32)}
    t["ep_first_step"] = (np.cumsum(t["ep_steps"]) - t["ep_steps"]).astype(np.int32)
    t["step_episode"] = np.repeat(np.arange(E), t["ep_steps"]).astype(np.int32)
    f16 = lambda *s: rng.normal(0, 1, s).astype(np.float16)  # noqa: E731
    vr = rng.normal(0, 1, (S, 12, 512))
    t["view_rgb"] = (vr / np.linalg.norm(vr, axis=-1, keepdims=True)).astype(np.float16)
    t["view_depth"] = np.abs(f16(S, 12, 128))
    t["view_sem_avg"] = np.abs(f16(S, 12, 64)) * np.float16(0.3)
    t["view_sem_max"] = t["view_sem_avg"] + np.abs(f16(S, 12, 64))
    t["view_landmark"] = f16(S, 12, 512) * np.float16(0.05)
    tok_view = np.full((S, L), -1, np.int8)
    tok_type = np.zeros((S, L), np.int8)
    tok_angle = np.zeros((S, L, 4), np.float16)
    tok_len = np.zeros(S, np.int16)
    n_entries = np.zeros(S, np.int16)
    step_ids = np.zeros((S, N), np.int16)
    visited = np.zeros((S, N), np.int8)
    label = np.zeros(S, np.int16)
    pos = np.zeros((S, N, 7), np.float16)
    pair = np.zeros((S, N, N), np.float16)
    offsets = [0]
    ce, cs, ct, cw = [], [], [], []
    s = 0
    for e, ep in enumerate(eps):
        s0 = s
        for st in ep:
            n = len(st["views"])
            tok_view[s, :n] = st["views"]
            tok_type[s, :n] = st["types"]
            a = np.array(st["angles"])
            tok_angle[s, :n] = np.stack([np.sin(a), np.cos(a), np.zeros(n), np.ones(n)], -1)
            tok_len[s] = n
            m = st["entries"]
            n_entries[s] = m
            step_ids[s, :m] = st["step_ids"]
            visited[s, :m] = st["visited"]
            label[s] = st["label"]
            pos[s, :m] = rng.normal(0, 1, (m, 7))
            d = rng.uniform(0, 0.3, (m, m))
            pair[s, :m, :m] = (d + d.T) / 2 * (1 - np.eye(m))
            for entry, lstep, tok, w in sorted(st["comp"]):
                ce.append(entry)
                cs.append(s0 + lstep)
                ct.append(tok)
                cw.append(w)
            offsets.append(len(ce))
            s += 1
    t.update({"tok_view": tok_view, "tok_angle": tok_angle, "tok_type": tok_type, "tok_len": tok_len,
              "n_entries": n_entries, "gmap_step_ids": step_ids, "gmap_pos_fts": pos, "gmap_visited": visited,
              "gmap_pair_dists": pair, "label": label, "executed": label.copy(),
              "comp_offsets": np.array(offsets, np.int64), "comp_entry": np.array(ce, np.int16),
              "comp_step": np.array(cs, np.int32), "comp_tok": np.array(ct, np.int16),
              "comp_weight": np.array(cw, np.float32)})
    if waypoint_features:  # FILD-Nav's waypoint inputs (vln train-data steps --waypoint-features)
        t["wp_depth"] = np.abs(f16(S, 12, 128, 4, 4))
        t["wp_dino"] = f16(S, 12, 768)
        t["wp_landmark"] = f16(S, 12, 512) * np.float16(0.05)
        t["wp_target"] = _targets(rng, S)
    return t, {"format": FORMATS["steps"], "episode_ids": [f"ep{e}" for e in range(E)]}


# (file prefix, task, shards): the four files train_models.py records, round 0 with the
# waypoint features, a DAgger round 1 of R2R-CE train and val_seen, and a val_unseen shard that
# nothing may read
STEP_FILES = (("r2r-ce-train-0", "r2r", 2), ("r2r-ce-train-1", "r2r", 1), ("rxr-ce-train-0", "rxr", 1),
              ("r2r-ce-bundledtrain-0", "r2r", 1), ("r2r-ce-val_seen-0", "r2r", 1), ("r2r-ce-val_seen-1", "r2r", 1),
              ("r2r-ce-val_unseen-0", "r2r", 1))


def write_all(out, seed=0, views=(2, 6), waypoints=(2, 24), episodes=6, landmark_in_waypoints=False):
    """Every kind of shard into `out` (a data root like target/train), named as `vln
    train-data` names them (<prefix>-NNNN.safetensors; views and waypoints with the prefixes
    `bundled` and `train`); returns the paths."""
    out = Path(out)
    rng = np.random.default_rng(seed)
    paths = []
    prefixes = ["bundled", "train"]
    for i in range(views[0]):
        p = out / "views" / f"{prefixes[i % 2]}-{i // 2:04d}.safetensors"
        _save(p, *views_shard(rng, views[1]))
        paths.append(p)
    for i in range(waypoints[0]):
        p = out / "waypoints" / f"{prefixes[i % 2]}-{i // 2:04d}.safetensors"
        _save(p, *waypoints_shard(rng, waypoints[1], landmark_in_waypoints))
        paths.append(p)
    bert, binfo = V.bert_tokenizer()
    xlmr, xinfo = V.xlmr_tokenizer()
    toks = {"r2r": (binfo["vocab_size"], (2, 3, 0)), "rxr": (xinfo["vocab_size"], (0, 2, 1))}
    for name, task, shards in STEP_FILES:
        vocab, specials = toks[task]
        for i in range(shards):
            p = out / "steps" / f"{name}-{i:04d}.safetensors"
            _save(p, *steps_shard(rng, episodes, vocab, specials, max_len=40 if task == "rxr" else 24,
                                  waypoint_features=name.endswith("-0")))
            paths.append(p)
    return paths


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    for p in write_all(a.out, a.seed):
        print(p)


if __name__ == "__main__":
    main()
