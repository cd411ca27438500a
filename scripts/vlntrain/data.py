"""The training data of docs/training.md: shard readers (safetensors.numpy), checks of every
shard against the format, preprocessing identical to vln's (src/models/preprocess.rs), the
phrases a view shows, waypoint heatmap targets, and the node-feature composition.

Shard folders under the data root (target/train), as `vln train-data` names them
(`--prefix P` writes P-NNNN.safetensors; the older P-shard-NNNN form is read too):
  views/<prefix>-NNNN.safetensors                         encoder pretraining (format vln-views/1)
  waypoints/<prefix>-NNNN.safetensors                     waypoint_predictor (vln-waypoints/1)
  steps/<dataset>-<round>-NNNN.safetensors                the planners (vln-steps/1); round 0
                                                          recorded with --waypoint-features also
                                                          trains FILD-Nav's waypoint predictors
"""
import json
import re
from pathlib import Path

import numpy as np
from safetensors import safe_open

# src/models/preprocess.rs, digit for digit
CLIP_MEAN = np.array([0.48145466, 0.4578275, 0.40821073], np.float32)
CLIP_STD = np.array([0.26862954, 0.26130258, 0.27577711], np.float32)
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)
DEPTH_MAX_M = np.float32(10.0)

NUM_VIEWS, NUM_ANGLES, NUM_DISTANCES = 12, 120, 12
HEATMAP_OFFSET = 5  # src/agents/etpnav/waypoints.rs

FORMATS = {"views": "vln-views/1", "waypoints": "vln-waypoints/1", "steps": "vln-steps/1"}
STEP_FILE = re.compile(r"^(?P<dataset>.+)-(?P<round>\d+)-(?:shard-)?(?P<shard>\d+)\.safetensors$")


class DataError(Exception):
    """A shard that does not follow docs/training.md."""


# -------------------------------------------------------------------------------------------
# Preprocessing (what vln feeds the encoders; the recorded views are already 224 / 256, which
# vln's bilinear resize passes through unchanged)
# -------------------------------------------------------------------------------------------
def _normalise(rgb, mean, std):
    """u8 (..., H, W, 3) -> f32 (..., 3, H, W): /255, (x - mean) / std, as rgb_to_chw."""
    x = rgb.astype(np.float32) / np.float32(255.0)
    x = (x - mean) / std
    return np.ascontiguousarray(np.moveaxis(x, -1, -3))


def clip_normalise(rgb):
    return _normalise(rgb, CLIP_MEAN, CLIP_STD)


def imagenet_normalise(rgb):
    return _normalise(rgb, IMAGENET_MEAN, IMAGENET_STD)


def depth_normalise(mm):
    """u16 millimetres (..., H, W) -> f32 (..., H, W, 1): metres clipped to [0, 10], / 10
    (depth_to_ddppo; missing depth 0 stays 0)."""
    m = mm.astype(np.float32) / np.float32(1000.0)
    return (np.clip(m, 0.0, DEPTH_MAX_M) / DEPTH_MAX_M)[..., None]


# -------------------------------------------------------------------------------------------
# Shards
# -------------------------------------------------------------------------------------------
def read_shard(path, names=None):
    """(tensors, metadata) of a safetensors shard; metadata values that are JSON are parsed."""
    path = Path(path)
    try:
        with safe_open(str(path), framework="np") as f:
            raw = f.metadata() or {}
            keys = list(f.keys())
            want = keys if names is None else [n for n in names if n in keys]
            arrays = {k: f.get_tensor(k) for k in want}
    except Exception as e:  # noqa: BLE001 - a truncated or foreign file
        raise DataError(f"{path}: not a readable safetensors file: {e}") from e
    meta = {}
    for k, v in raw.items():
        try:
            meta[k] = json.loads(v)
        except (TypeError, ValueError):
            meta[k] = v
    if names is not None:
        missing = [n for n in names if n not in keys]
        if missing:
            raise DataError(f"{path}: missing tensors {missing} (it has {sorted(keys)})")
    return arrays, meta


def shard_keys(path):
    with safe_open(str(path), framework="np") as f:
        return list(f.keys())


def views_shards(root):
    """Every views shard (all prefixes), sorted by name: the last one is the held-out shard."""
    return sorted((Path(root) / "views").glob("*.safetensors"))


def waypoint_shards(root):
    return sorted((Path(root) / "waypoints").glob("*.safetensors"))


def step_shards(root):
    """{dataset: {round: [paths]}} of the step shards."""
    out = {}
    for p in sorted((Path(root) / "steps").glob("*.safetensors")):
        m = STEP_FILE.match(p.name)
        if not m:
            raise DataError(f"{p}: not named <dataset>-<round>-NNNN.safetensors")
        out.setdefault(m["dataset"], {}).setdefault(int(m["round"]), []).append(p)
    return out


def check(cond, path, msg):
    if not cond:
        raise DataError(f"{path}: {msg}")


def check_tensor(arrays, path, name, dtype, shape):
    """`shape`: ints fixed, strings named symbols (bound on first use, in `shape`'s dict)."""
    a = arrays.get(name)
    check(a is not None, path, f"no tensor `{name}`")
    check(a.dtype == np.dtype(dtype), path, f"`{name}`: dtype {a.dtype}, the format has {np.dtype(dtype)}")
    return a


def check_shapes(arrays, path, spec):
    """spec: {name: (dtype, dims)}; dims ints or symbol names. Returns the symbols' sizes."""
    sizes = {}
    for name, (dtype, dims) in spec.items():
        a = check_tensor(arrays, path, name, dtype, dims)
        check(a.ndim == len(dims), path, f"`{name}`: shape {list(a.shape)}, the format has {list(dims)}")
        for ax, (want, got) in enumerate(zip(dims, a.shape)):
            if isinstance(want, int):
                check(got == want, path, f"`{name}` axis {ax}: {got}, the format fixes {want}")
            else:
                have = sizes.setdefault(want, got)
                check(have == got, path, f"`{name}` axis {ax}: {got}, but {want} = {have} elsewhere")
    return sizes


def check_format(meta, path, kind):
    fmt = meta.get("format")
    check(fmt == FORMATS[kind], path, f"metadata format {fmt!r}, expected {FORMATS[kind]!r}")


VIEWS_SPEC = {
    "rgb": ("u1", ["P", 12, 224, 224, 3]), "depth": ("u2", ["P", 12, 256, 256]),
    "class_map": ("u1", ["P", 12, 56, 56]), "colour_map": ("u1", ["P", 12, 56, 56]),
    "room_map": ("u1", ["P", 12, 56, 56]), "room": ("u1", ["P"]), "free": ("f2", ["P", 12, 16]),
    "wp_target": ("u1", ["P", 120, 12]), "profile": ("u1", ["P"]),
}
WAYPOINTS_SPEC = {
    "depth_features": ("f2", ["P", 12, 128, 4, 4]), "rgb_dino": ("f2", ["P", 12, 768]),
    "wp_target": ("u1", ["P", 120, 12]), "profile": ("u1", ["P"]),
}
STEPS_SPEC = {
    "instr_ids": ("i4", ["E", "T"]), "instr_len": ("i4", ["E"]), "ep_first_step": ("i4", ["E"]),
    "ep_steps": ("i4", ["E"]), "step_episode": ("i4", ["S"]), "view_rgb": ("f2", ["S", 12, 512]),
    "view_depth": ("f2", ["S", 12, 128]), "view_sem_avg": ("f2", ["S", 12, 64]), "view_sem_max": ("f2", ["S", 12, 64]),
    "view_landmark": ("f2", ["S", 12, 512]), "tok_view": ("i1", ["S", "L"]), "tok_angle": ("f2", ["S", "L", 4]),
    "tok_type": ("i1", ["S", "L"]), "tok_len": ("i2", ["S"]), "n_entries": ("i2", ["S"]),
    "gmap_step_ids": ("i2", ["S", "N"]), "gmap_pos_fts": ("f2", ["S", "N", 7]), "gmap_visited": ("i1", ["S", "N"]),
    "gmap_pair_dists": ("f2", ["S", "N", "N"]), "label": ("i2", ["S"]), "executed": ("i2", ["S"]),
    "comp_offsets": ("i8", ["S1"]), "comp_entry": ("i2", ["K"]), "comp_step": ("i4", ["K"]),
    "comp_tok": ("i2", ["K"]), "comp_weight": ("f4", ["K"]),
}


# FILD-Nav's waypoint inputs per step, in round-0 step shards recorded with --waypoint-features
# (views clockwise from straight ahead, as the waypoint contracts): read as the waypoint
# shards' names (depth_features, rgb_dino, landmark, wp_target)
STEP_WP_SPEC = {
    "wp_depth": ("f2", ["S", 12, 128, 4, 4]), "wp_dino": ("f2", ["S", 12, 768]), "wp_landmark": ("f2", ["S", 12, 512]),
    "wp_target": ("u1", ["S", 120, 12]),
}
STEP_WP_NAMES = {"wp_depth": "depth_features", "wp_dino": "rgb_dino", "wp_landmark": "landmark", "wp_target": "wp_target"}


def read_step_waypoints(path):
    """The waypoint inputs and targets of a step shard, named as in a waypoint shard."""
    have = shard_keys(path)
    missing = [k for k in STEP_WP_SPEC if k not in have]
    if missing:
        raise DataError(f"{path}: no {', '.join(missing)}: FILD-Nav's waypoint predictors train on round-0 step shards "
                        f"recorded with `vln train-data steps --waypoint-features` (docs/training.md)")
    a, meta = read_shard(path, list(STEP_WP_SPEC))
    check_format(meta, path, "steps")
    check_shapes(a, path, STEP_WP_SPEC)
    check(np.all(a["wp_target"] <= 1), path, "wp_target is not 0/1")
    for k in ("wp_depth", "wp_dino", "wp_landmark"):
        check(np.all(np.isfinite(a[k])), path, f"`{k}` has non-finite values")
    return {STEP_WP_NAMES[k]: v for k, v in a.items()}


def validate_views(arrays, meta, path):
    check_format(meta, path, "views")
    sizes = check_shapes(arrays, path, {k: v for k, v in VIEWS_SPEC.items() if k in arrays})
    for k in ("classes", "colours", "rooms"):
        check(isinstance(meta.get(k), list), path, f"metadata `{k}` is not a JSON list")
    nc, nk, nr = len(meta["classes"]), len(meta["colours"]), len(meta["rooms"])
    if "class_map" in arrays:
        cm = arrays["class_map"]
        check(np.all((cm <= nc) | (cm == 255)), path, f"class_map values beyond 1 + {nc - 1} (and 255)")
    if "colour_map" in arrays:
        check(np.all(arrays["colour_map"] <= nk), path, f"colour_map values beyond {nk}")
    if "room_map" in arrays:
        rm = arrays["room_map"]
        check(np.all((rm < nr) | (rm == 255)), path, f"room_map values beyond {nr - 1} (and 255)")
    if "wp_target" in arrays:
        check(np.all(arrays["wp_target"] <= 1), path, "wp_target is not 0/1")
    return sizes


def validate_waypoints(arrays, meta, path):
    check_format(meta, path, "waypoints")
    spec = dict(WAYPOINTS_SPEC)
    if "landmark" in arrays:
        spec["landmark"] = ("f2", ["P", 12, 512])
    for k in ("depth_features", "wp_target"):
        check(k in arrays, path, f"no tensor `{k}`")
    sizes = check_shapes(arrays, path, {k: v for k, v in spec.items() if k in arrays})
    check(np.all(arrays["wp_target"] <= 1), path, "wp_target is not 0/1")
    return sizes


def validate_steps(a, meta, path):
    """Shapes, dtypes and the internal consistency of a step shard (episodes, tokens, entries,
    labels, the composition matrix)."""
    check_format(meta, path, "steps")
    sz = check_shapes(a, path, STEPS_SPEC)
    S, E, L, N = sz["S"], sz["E"], sz["L"], sz["N"]
    check(sz["S1"] == S + 1, path, f"comp_offsets has {sz['S1']} entries for {S} steps (S + 1 needed)")
    first, steps = a["ep_first_step"].astype(np.int64), a["ep_steps"].astype(np.int64)
    check(np.all(steps >= 1), path, "an episode without planning steps")
    check(np.all(first[1:] == first[:-1] + steps[:-1]) and first[0] == 0 and first[-1] + steps[-1] == S, path,
          "episodes' steps are not consecutive and complete (ep_first_step / ep_steps)")
    check(np.array_equal(a["step_episode"], np.repeat(np.arange(E), steps)), path, "step_episode disagrees with ep_first_step / ep_steps")
    il = a["instr_len"]
    check(np.all((il >= 2) & (il <= a["instr_ids"].shape[1])), path, "instr_len outside 2..T")
    tl, ne = a["tok_len"].astype(np.int64), a["n_entries"].astype(np.int64)
    check(np.all((tl >= 1) & (tl <= L)), path, "tok_len outside 1..L")
    check(np.all((ne >= 2) & (ne <= N)), path, "n_entries outside 2..N (stop and the current node at least)")
    tv, tt = a["tok_view"], a["tok_type"]
    valid_tok = np.arange(L)[None, :] < tl[:, None]
    check(np.all((tv[valid_tok] >= 0) & (tv[valid_tok] < 12)), path, "tok_view outside 0..11 within tok_len")
    check(np.all(np.isin(tt[valid_tok], (1, 2))), path, "tok_type not 1/2 within tok_len")
    check(np.all(tt[~valid_tok] == 0) and np.all(tv[~valid_tok] == -1), path, "token padding is not type 0 / view -1")
    valid_ent = np.arange(N)[None, :] < ne[:, None]
    vis = a["gmap_visited"]
    check(np.all(vis[:, 0] == 0), path, "the stop entry (0) is marked visited")
    check(np.all(vis[~valid_ent] == 0), path, "padding entries marked visited")
    check(np.all(vis[:, 1] == 1), path, "entry 1 is not a visited node (entries: stop, visited nodes, ghosts)")
    lab = a["label"].astype(np.int64)
    check(np.all((lab >= 0) & (lab < ne)), path, "label outside 0..n_entries-1")
    check(np.all(vis[np.arange(S), lab] == 0), path, "a label names a visited node (labels are stop or a ghost)")
    off = a["comp_offsets"]
    K = a["comp_entry"].shape[0]
    check(off[0] == 0 and off[-1] == K and np.all(np.diff(off) >= 0), path, "comp_offsets not 0 .. K, non-decreasing")
    tgt = np.repeat(np.arange(S), np.diff(off))
    ce, cs, ct = a["comp_entry"].astype(np.int64), a["comp_step"].astype(np.int64), a["comp_tok"].astype(np.int64)
    check(np.all((ce >= 1) & (ce < ne[tgt])), path, "comp_entry outside 1..n_entries-1 (the stop entry has no non-zeros)")
    ep = a["step_episode"]
    check(np.all((cs >= 0) & (cs <= tgt)), path, "comp_step is a later step (or negative)")
    check(np.all(ep[np.clip(cs, 0, S - 1)] == ep[tgt]), path, "comp_step is a step of another episode")
    check(np.all((ct >= 0) & (ct < tl[np.clip(cs, 0, S - 1)])), path, "comp_tok outside the token's step's tok_len")
    w = a["comp_weight"]
    check(np.all(np.isfinite(w) & (w > 0)), path, "comp_weight not finite and > 0")
    # every entry but stop has a feature; a visited node's weights sum to 1 (a mean)
    has = np.zeros((S, N), bool)
    has[tgt, ce] = True
    check(np.array_equal(has[:, 1:], valid_ent[:, 1:]), path, "an entry without non-zeros (or padding with some)")
    for name in ("view_rgb", "view_depth", "view_sem_avg", "view_sem_max", "view_landmark", "tok_angle",
                 "gmap_pos_fts", "gmap_pair_dists"):
        check(np.all(np.isfinite(a[name])), path, f"`{name}` has non-finite values")
    return sz


# -------------------------------------------------------------------------------------------
# Views: what each view shows
# -------------------------------------------------------------------------------------------
def room_phrase(name):
    """A room kind's words as the instructions use them: LivingRoom / living_room -> living room."""
    s = re.sub(r"(?<=[a-z])(?=[A-Z])", " ", str(name)).replace("_", " ").replace("-", " ")
    return " ".join(s.lower().split())


class Concepts:
    """The phrase vocabulary of one world (classes, colours, rooms of a shard's metadata):
    concept ids 0..C-1 = classes, C..C+K*C-1 = (colour, class) pairs, then rooms."""

    def __init__(self, classes, colours, rooms):
        self.classes, self.colours, self.rooms = list(classes), list(colours), [room_phrase(r) for r in rooms]
        C, K, R = len(self.classes), len(self.colours), len(self.rooms)
        self.C, self.K, self.R = C, K, R
        self.n = C + K * C + R
        self.phrases = list(self.classes) + [f"{k} {c}" for c in self.classes for k in self.colours] + self.rooms
        self.kind = np.array(["class"] * C + ["pair"] * (K * C) + ["room"] * R)

    def pair(self, colour, cls):
        return self.C + cls * self.K + colour

    def room(self, r):
        return self.C + self.K * self.C + r

    def same(self, other):
        return (self.classes, self.colours, self.rooms) == (other.classes, other.colours, other.rooms)


def view_stats(class_map, colour_map, room_map, concepts):
    """Per view (V = flattened leading axes): class shares (V,C), colour shares (V,K), room
    shares (V,R) over the 56 x 56 pixel centres, and (colour, class) shares (V,C,K)."""
    cm = class_map.reshape(-1, 56 * 56).astype(np.int64)
    km = colour_map.reshape(-1, 56 * 56).astype(np.int64)
    rm = room_map.reshape(-1, 56 * 56).astype(np.int64)
    V, n = cm.shape[0], 56 * 56
    C, K, R = concepts.C, concepts.K, concepts.R
    base = np.arange(V)[:, None]
    cls = np.where((cm >= 1) & (cm <= C), cm - 1, C)  # C: structure or nothing
    col = np.where((km >= 1) & (km <= K), km - 1, K)  # K: no colour
    room = np.where(rm < R, rm, R)
    cc = np.bincount((base * (C + 1) + cls).ravel(), minlength=V * (C + 1)).reshape(V, C + 1)[:, :C] / n
    kk = np.bincount((base * (K + 1) + col).ravel(), minlength=V * (K + 1)).reshape(V, K + 1)[:, :K] / n
    rr = np.bincount((base * (R + 1) + room).ravel(), minlength=V * (R + 1)).reshape(V, R + 1)[:, :R] / n
    code = cls * (K + 1) + col
    pair = np.bincount((base * ((C + 1) * (K + 1)) + code).ravel(), minlength=V * (C + 1) * (K + 1))
    pair = pair.reshape(V, C + 1, K + 1)[:, :C, :K] / n
    return cc.astype(np.float32), kk.astype(np.float32), rr.astype(np.float32), pair.astype(np.float32)


def visible_concepts(cc, rr, pair, concepts, class_share=0.02, colour_share=0.3, room_share=0.25):
    """(V, n_concepts) bool: a class covering >= class_share of the view; a (colour, class) pair
    whose colour covers >= colour_share of that class's pixels; a room kind covering >= room_share."""
    V, C, K = pair.shape
    vis = np.zeros((V, concepts.n), bool)
    cls_vis = cc >= class_share
    vis[:, :C] = cls_vis
    frac = pair / np.maximum(cc[:, :, None], 1e-9)
    pv = (frac >= colour_share) & cls_vis[:, :, None]
    vis[:, C:C + K * C] = pv.reshape(V, C * K)
    vis[:, C + K * C:] = rr >= room_share
    return vis


# -------------------------------------------------------------------------------------------
# Waypoint heatmaps
# -------------------------------------------------------------------------------------------
def raw_from_rolled(t):
    """Rows clockwise from straight ahead (wp_target, vln's rolled heatmap) -> the contract's raw
    rows view*10 + k: raw[r] = rolled[(r - 5) mod 120] (waypoints.rs `roll` is the inverse)."""
    return np.roll(t, HEATMAP_OFFSET, axis=-2)


def rolled_from_raw(raw):
    """waypoints.rs `roll`: rolled[i] = raw[(i + 5) mod 120]."""
    return np.roll(raw, -HEATMAP_OFFSET, axis=-2)


def gaussian_heatmap(target, sigma_angle=2.0, sigma_dist=1.0):
    """(P,120,12) 0/1 ground truth -> (P,120,12) in [0,1]: for each cell the max over the ground
    truth cells of exp(-da^2 / 2 sa^2 - dd^2 / 2 sd^2), da circular over the 120 angle rows
    (CWP/ETPNav's Gaussian-smoothed waypoint targets)."""
    P = target.shape[0]
    out = np.zeros(target.shape, np.float32)
    a = np.arange(NUM_ANGLES)[:, None]
    d = np.arange(NUM_DISTANCES)[None, :]
    for p in range(P):
        pts = np.argwhere(target[p] > 0)
        if len(pts) == 0:
            continue
        da = np.abs(a[None] - pts[:, 0, None, None])
        da = np.minimum(da, NUM_ANGLES - da)
        dd = d[None] - pts[:, 1, None, None]
        g = np.exp(-da ** 2 / (2 * sigma_angle ** 2) - dd ** 2 / (2 * sigma_dist ** 2))
        out[p] = g.max(0)
    return out


def softmax_np(x):
    e = np.exp(x - x.max())
    return e / e.sum()


def nms(m, rows, cols, max_predictions=5, sigma=(7.0, 5.0)):
    """waypoints.rs `nms` (ETPNav's), quirks included."""
    supp = m.copy()
    picked = []
    for _ in range(max_predictions):
        ix = int(np.argmax(supp))
        if ix not in picked:
            picked.append(ix)
        y_mu, x_mu = ix / cols, ix % cols
        r = np.arange(rows)[:, None]
        c = np.arange(cols)[None, :]
        xd = c - x_mu
        xd = np.minimum(np.abs(xd), np.abs(xd + cols))
        hit = (np.abs(r - y_mu) <= sigma[1]) & (xd <= sigma[0])
        supp = np.where(hit.ravel(), 0.0, supp)
    return picked


def peaks(raw_logits):
    """waypoints.rs `peaks`: raw (120,12) logits -> [(angle row clockwise, distance bin)]."""
    probs = softmax_np(rolled_from_raw(raw_logits).astype(np.float64).ravel()).astype(np.float32)
    return peaks_from_probs(probs.reshape(NUM_ANGLES, NUM_DISTANCES))


def peaks_from_probs(p):
    """waypoints.rs `peaks_from_probs` on a rolled (120,12) probability map."""
    padded = np.concatenate([p[-1:], p, p[:1]], 0).ravel()
    kept = [ix for ix in nms(padded, NUM_ANGLES + 2, NUM_DISTANCES)
            if 1 <= ix // NUM_DISTANCES <= NUM_ANGLES and padded[ix] != 0.0]
    return [(ix // NUM_DISTANCES - 1, ix % NUM_DISTANCES) for ix in sorted(kept)]


def waypoint_scores(raw_logits, target, angle_tol=3, dist_tol=2):
    """Precision and recall of vln's peaks against the ground-truth cells (a peak within
    +-angle_tol rows and +-dist_tol bins of a ground-truth cell is a hit). Sums over panoramas."""
    tp = npred = gt_hit = ngt = 0
    for raw, t in zip(raw_logits, target):
        pk = peaks(raw)
        gt = np.argwhere(t > 0)
        npred += len(pk)
        ngt += len(gt)
        if len(gt) == 0 or not pk:
            continue
        pk = np.array(pk)
        da = np.abs(pk[:, None, 0] - gt[None, :, 0])
        da = np.minimum(da, NUM_ANGLES - da)
        near = (da <= angle_tol) & (np.abs(pk[:, None, 1] - gt[None, :, 1]) <= dist_tol)
        tp += int(near.any(1).sum())
        gt_hit += int(near.any(0).sum())
    return tp, npred, gt_hit, ngt


# -------------------------------------------------------------------------------------------
# Steps: episodes, composition, batches
# -------------------------------------------------------------------------------------------
def angle_feature(cw):
    """(sin, cos) of a clockwise heading and of elevation 0 (stages.rs angle_feature)."""
    return np.array([np.sin(cw), np.cos(cw), 0.0, 1.0], np.float32)


# MV-Topo's 12 view tokens: counter-clockwise view j at clockwise angle (1 - j/12) 2 pi
MVTOPO_ANGLES = np.stack([angle_feature((1.0 - j / NUM_VIEWS) * 2 * np.pi) for j in range(NUM_VIEWS)])


class StepShard:
    """One step shard in memory, checked, with the per-row composition decoded:
    comp rows (target step, entry, source step, token, weight) and the view composition
    (target step, entry, source step, view, weight) that MV-Topo's tokens and FILD-Nav's landmark
    features use: a visited node is the mean of its step's 12 views, a ghost the view of each
    candidate token that saw it, with the token's weight."""

    def __init__(self, path, dataset="", round_=0):
        self.path, self.dataset, self.round = Path(path), dataset, round_
        # the planners' tensors only (a round-0 shard's wp_* waypoint inputs are read by the
        # FILD-Nav waypoint stage, shard by shard)
        self.a, self.meta = read_shard(path, list(STEPS_SPEC))
        self.sizes = validate_steps(self.a, self.meta, path)
        a = self.a
        off = a["comp_offsets"]
        self.S, self.E = self.sizes["S"], self.sizes["E"]
        self.first = a["ep_first_step"].astype(np.int64)
        self.nsteps = a["ep_steps"].astype(np.int64)
        tgt = np.repeat(np.arange(self.S), np.diff(off))
        ce, cs, ct = a["comp_entry"].astype(np.int64), a["comp_step"].astype(np.int64), a["comp_tok"].astype(np.int64)
        w = a["comp_weight"].astype(np.float32)
        self.comp = (tgt, ce, cs, ct, w)
        visited = a["gmap_visited"][tgt, ce] == 1
        gv = a["tok_view"][cs, ct].astype(np.int64)
        g = ~visited
        rows = [(tgt[g], ce[g], cs[g], gv[g], w[g])]
        key = tgt[visited] * self.sizes["N"] + ce[visited]
        _, first_row, inverse = np.unique(key, return_index=True, return_inverse=True)
        vt, ve, vs = tgt[visited][first_row], ce[visited][first_row], cs[visited][first_row]
        if not np.array_equal(cs[visited], vs[inverse]):
            raise DataError(f"{path}: a visited node's non-zeros come from more than one step")
        rows.append((np.repeat(vt, 12), np.repeat(ve, 12), np.repeat(vs, 12), np.tile(np.arange(12), len(vt)),
                     np.full(12 * len(vt), 1.0 / 12, np.float32)))
        self.vcomp = tuple(np.concatenate(c) for c in zip(*rows))
        # MV-Topo nav types: 1 where a candidate token shows the view, else 2
        nav = np.full((self.S, 12), 2, np.int64)
        si, li = np.nonzero(a["tok_type"] == 1)
        nav[si, a["tok_view"][si, li].astype(np.int64)] = 1
        self.view_nav = nav
        # composition rows grouped by target step's episode
        self.comp_by_ep = np.searchsorted(tgt, self.first), np.searchsorted(tgt, self.first + self.nsteps)
        vt_sorted = np.argsort(self.vcomp[0], kind="stable")
        self.vcomp = tuple(c[vt_sorted] for c in self.vcomp)
        self.vcomp_by_ep = (np.searchsorted(self.vcomp[0], self.first),
                            np.searchsorted(self.vcomp[0], self.first + self.nsteps))


class StepData:
    """The episodes of some step shards (one or more datasets / rounds)."""

    def __init__(self, shards):
        self.shards = list(shards)
        self.episodes = [(si, e) for si, sh in enumerate(self.shards) for e in range(sh.E)]

    @property
    def n_steps(self):
        return sum(sh.S for sh in self.shards)

    def __len__(self):
        return len(self.episodes)

    def batches(self, rng, steps_per_batch, shuffle=True):
        """Lists of episodes with about steps_per_batch planning steps each."""
        order = rng.permutation(len(self.episodes)) if shuffle else np.arange(len(self.episodes))
        out, cur, n = [], [], 0
        for i in order:
            si, e = self.episodes[i]
            cur.append((si, e))
            n += int(self.shards[si].nsteps[e])
            if n >= steps_per_batch:
                out.append(cur)
                cur, n = [], 0
        if cur:
            out.append(cur)
        return out


def make_batch(data, eps, pad_id, want=("tokens",)):
    """Tensors (NumPy) for the episodes `eps` of `data`: one row per episode (text) and one per
    planning step; N and L cut to the batch's largest. `want`: "tokens" (the panorama encoder's
    inputs and composition), "views" (view features, the view composition, MV-Topo nav types),
    "landmark" (view_landmark)."""
    steps = []  # (shard, global step)
    ep_rows = []
    for si, e in eps:
        sh = data.shards[si]
        ep_rows.append((sh, e))
        steps += [(si, s) for s in range(sh.first[e], sh.first[e] + sh.nsteps[e])]
    S = len(steps)
    L = max(int(data.shards[si].a["tok_len"][s]) for si, s in steps)
    N = max(int(data.shards[si].a["n_entries"][s]) for si, s in steps)
    T = max(int(sh.a["instr_len"][e]) for sh, e in ep_rows)
    b = {"S": S, "N": N, "L": L}
    ids = np.full((len(eps), T), pad_id, np.int64)
    mask = np.zeros((len(eps), T), np.int64)
    for i, (sh, e) in enumerate(ep_rows):
        n = int(sh.a["instr_len"][e])
        ids[i, :n] = sh.a["instr_ids"][e, :n]
        mask[i, :n] = 1
    b["ids"], b["ids_mask"] = ids, mask
    b["step_ep"] = np.concatenate([np.full(int(data.shards[si].nsteps[e]), i) for i, (si, e) in enumerate(eps)])

    def gather(name, cut=None, dtype=None):
        """The episodes' rows of `name`, axes after the first cut or padded to `cut` (shards
        are padded to their own largest N and L; padding keeps the shard's padding value)."""
        parts = []
        for si, e in eps:
            sh = data.shards[si]
            x = sh.a[name][sh.first[e]:sh.first[e] + sh.nsteps[e]]
            if cut:
                x = x[(slice(None),) + tuple(slice(0, c) for c in cut)]
                short = [(0, 0)] + [(0, c - n) for c, n in zip(cut, x.shape[1:1 + len(cut)])] + [(0, 0)] * (x.ndim - 1 - len(cut))
                if any(p[1] for p in short):
                    x = np.pad(x, short, constant_values=-1 if name == "tok_view" else 0)
            parts.append(x)
        x = np.concatenate(parts)
        return x.astype(dtype) if dtype else x

    ne = gather("n_entries", dtype=np.int64)
    b["gmap_masks"] = (np.arange(N)[None, :] < ne[:, None]).astype(np.int64)
    b["gmap_step_ids"] = gather("gmap_step_ids", (N,), np.int64) * b["gmap_masks"]
    b["gmap_pos_fts"] = gather("gmap_pos_fts", (N,), np.float32)
    b["gmap_visited"] = gather("gmap_visited", (N,), np.int64)
    b["gmap_pair_dists"] = gather("gmap_pair_dists", (N, N), np.float32)
    b["label"] = gather("label", dtype=np.int64)
    # composition rows with local indices: target s*N + entry, source s*L + tok (or s*12 + view)
    local0 = np.cumsum([0] + [int(data.shards[si].nsteps[e]) for si, e in eps])[:-1]

    def rows(which, src_w):
        tg, sr, ww = [], [], []
        for (si, e), l0 in zip(eps, local0):
            sh = data.shards[si]
            comp, (lo, hi) = (sh.comp, sh.comp_by_ep) if which == "comp" else (sh.vcomp, sh.vcomp_by_ep)
            t, en, cs, k, w = (c[lo[e]:hi[e]] for c in comp)
            tg.append((t - sh.first[e] + l0) * N + en)
            sr.append((cs - sh.first[e] + l0) * src_w + k)
            ww.append(w)
        return np.concatenate(tg), np.concatenate(sr), np.concatenate(ww).astype(np.float32)

    if "tokens" in want:
        tv = gather("tok_view", (L,), np.int64)
        valid = tv >= 0
        tvc = np.where(valid, tv, 0)
        vr = gather("view_rgb", dtype=np.float32)
        vd = gather("view_depth", dtype=np.float32)
        si_ = np.arange(S)[:, None]
        b["tok_rgb"] = vr[si_, tvc] * valid[..., None]
        b["tok_depth"] = vd[si_, tvc] * valid[..., None]
        b["tok_angle"] = gather("tok_angle", (L,), np.float32)
        b["tok_type"] = gather("tok_type", (L,), np.int64)
        b["tok_len"] = gather("tok_len", dtype=np.int64)
        b["comp"] = rows("comp", L)
        if "views" in want:
            b["view_rgb"], b["view_depth"] = vr, vd
    elif "views" in want:
        b["view_rgb"] = gather("view_rgb", dtype=np.float32)
        b["view_depth"] = gather("view_depth", dtype=np.float32)
    if "views" in want:
        b["view_sem_avg"] = gather("view_sem_avg", dtype=np.float32)
        b["view_sem_max"] = gather("view_sem_max", dtype=np.float32)
        b["view_nav"] = np.concatenate([data.shards[si].view_nav[data.shards[si].first[e]:data.shards[si].first[e] + data.shards[si].nsteps[e]] for si, e in eps])
    if "views" in want or "landmark" in want:
        b["vcomp"] = rows("vcomp", 12)
    if "landmark" in want:
        b["view_landmark"] = gather("view_landmark", dtype=np.float32)
    return b


def load_steps(paths_by_round, dataset, rounds=None):
    shards = []
    for r, paths in sorted(paths_by_round.items()):
        if rounds is not None and r not in rounds:
            continue
        shards += [StepShard(p, dataset, r) for p in paths]
    return shards
