"""The training stages of docs/training.md: `encoders` (views shards), `waypoints` (waypoint
shards: waypoint_predictor), `fild_waypoints` (the round-0 step shards' waypoint features:
FILD-Nav's two predictors), `planner` (step shards: every planner set of
models.PLANNER_SETS, end to end, in lockstep). Every stage is seeded, logs every loss to
<logs>/<stage>.jsonl, plots <plots>/<stage>.png (a planner run with --sets: <stage>.<set>...png), writes <ckpt>/<set>/<stem>.pt (the chosen
checkpoint) and <ckpt>/last/<set>/<stem>.pt (the last one), and records wall times in
<logs>/times.json.
"""
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from . import data as D
from . import models as M
from .logs import Log, Timer, Times, plot

# Optimiser steps per module (the budget); train_models.py --budget NAME=STEPS overrides.
# `waypoints` is each waypoint predictor's budget (the FILD-Nav pair shares its batches),
# `planner` every planner set's, per DAgger round. Measured per step on the 2-core machine
# with one torch thread at the default widths, on fake shards of the real sizes (48 views, 64
# panoramas, ~48 planning steps with up to 35 entries): encoders 0.22 / 0.31 / 0.21 / 0.20 s
# (clip pair / dinov2 / semantic / depth), 1.4 s for all four with batch preparation; waypoint
# predictor 0.033 s, the FILD-Nav pair 0.12 s; planner 0.19 s per set, 1.15 s for the six: about
# 60 min encoders, 5 min waypoints, 12 min fild_waypoints, 65 min per planner round.
BUDGETS = {
    "clip": 2500, "dinov2": 2000, "semantic_encoder": 2000, "depth_encoder": 2000, "landmark_scorer": 1500,
    "landmark_panoramas": 2000, "waypoints": 4000, "planner": 3000,
}
SMOKE_BUDGETS = {k: 3 for k in BUDGETS} | {"landmark_panoramas": 4}
BATCH = {"views": 48, "landmark": 64, "waypoints": 64, "steps": 48}
SMOKE_BATCH = {"views": 8, "landmark": 8, "waypoints": 8, "steps": 12}
# The planner sets' peak rate: 1e-3 reached val_seen teacher-forced accuracy 0.606 in 400 steps
# where 2e-4 reached 0.587 (the ETPNav set on the bundled train / val_seen round-0 shards only;
# chosen on val_seen, never val_unseen).
LR = {"cnn": 1e-3, "transformer": 3e-4, "planner": 1e-3}


@dataclass
class Config:
    root: Path
    ckpt: Path
    logs: Path
    plots: Path
    seed: int = 0
    threads: int = 1
    arch: str = "default"
    smoke: bool = False
    budgets: dict = field(default_factory=dict)
    rates: dict = field(default_factory=dict)  # peak learning rates over LR (train_models.py --lr)
    eval_every: int = 250
    rounds: list = None  # DAgger rounds of the step shards (None: all)
    val_views: int = 384
    val_panoramas: int = 256
    tag: str = ""  # appended to the stage's log, plot and times names (DAgger rounds: ".round1")
    warm_start: bool = False  # planner: start every set from its previous chosen checkpoint
    planner_sets: list = None  # planner: the sets to train (None: all of models.PLANNER_SETS)
    arch_overrides: dict = field(default_factory=dict)  # {stem: {key: value}} over the preset (--arch-set)
    fresh: list = field(default_factory=list)  # planner: stems built from the seed even with warm_start

    def __post_init__(self):
        if self.smoke:
            self.val_views, self.val_panoramas = min(self.val_views, 24), min(self.val_panoramas, 6)

    def budget(self, name):
        b = dict(SMOKE_BUDGETS if self.smoke else BUDGETS)
        b.update(self.budgets)
        return int(b[name])

    def lr(self, name):
        return float(self.rates.get(name, LR[name]))

    def batch(self, name):
        return (SMOKE_BATCH if self.smoke else BATCH)[name]

    @property
    def every(self):
        return 2 if self.smoke else self.eval_every


def seed_all(seed, threads):
    torch.manual_seed(seed)
    np.random.seed(seed % (2 ** 32))
    torch.set_num_threads(max(1, threads))


class Schedule:
    """Linear warm-up over 5 % of the steps, then cosine to 10 % of the rate."""

    def __init__(self, opt, total, lr):
        self.opt, self.total, self.lr = opt, max(1, total), lr
        self.warm = max(1, total // 20)

    def step(self, i):
        if i < self.warm:
            f = (i + 1) / self.warm
        else:
            f = 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, (i - self.warm) / max(1, self.total - self.warm))))
        for g in self.opt.param_groups:
            g["lr"] = self.lr * f


def adamw(params, lr, weight_decay=0.01):
    """AdamW; no weight decay on vectors and scalars (biases, norms, the logit scale)."""
    params = [p for p in params if p.requires_grad]
    decay = [p for p in params if p.dim() >= 2]
    rest = [p for p in params if p.dim() < 2]
    return torch.optim.AdamW([{"params": decay, "weight_decay": weight_decay}, {"params": rest, "weight_decay": 0.0}], lr=lr)


def clip_grads(params, norm=1.0):
    torch.nn.utils.clip_grad_norm_([p for p in params if p.grad is not None], norm)


class Stage:
    """Shared state of one stage: config, log, timers, checkpoint writing."""

    def __init__(self, cfg, name):
        self.cfg, self.name = cfg, name
        seed_all(cfg.seed, cfg.threads)
        self.rng = np.random.default_rng(cfg.seed)
        self.log = Log(cfg.logs, name + cfg.tag)
        self.timer = Timer()
        self.t0 = time.time()
        self.archs = {}

    def build(self, stem):
        arch = M.arch_for(stem, self.cfg.arch)
        arch.update(self.cfg.arch_overrides.get(stem, {}))
        self.archs[stem] = arch
        return M.build(stem, arch)

    def save(self, set_, stem, module, meta, heads=None, last=False):
        """<ckpt>/<set>/<stem>.pt (the chosen checkpoint) or <ckpt>/last/<set>/<stem>.pt."""
        path = ckpt_path(self.cfg.ckpt, set_, stem, last)
        M.save_ckpt(path, stem, self.archs[stem], module, {"stage": self.name + self.cfg.tag, "set": set_,
                                                            "seed": self.cfg.seed, **meta}, heads)
        tok = M.STEMS[stem][3]
        if tok:
            import models_vocab as V
            V.write_json(M.tokenizer_json(tok)[0], path.with_name(f"{stem}.tokenizer.json"))

    def finish(self, modules_s, phases=None, extra=None):
        total = time.time() - self.t0
        tagged = self.name + self.cfg.tag
        Times(self.cfg.logs / "times.json").set_stage(tagged, total, modules_s, phases, extra)
        # processes that split the planner sets (--sets) may share --plots: the file names its sets
        sets = "".join(f".{x}" for x in self.cfg.planner_sets or ()) if self.name == "planner" else ""
        png = plot(self.log.path, self.cfg.plots / f"{tagged}{sets}.png", title=f"vln trained set: {tagged}{sets} stage")
        print(f"train[{self.name}]: {total:.1f} s; log {self.log.path}; curves {png}", flush=True)
        return total


def say(msg):
    print(msg, flush=True)


def ckpt_path(root, set_, stem, last=False):
    return Path(root) / ("last" if last else "") / set_ / f"{stem}.pt"


# -------------------------------------------------------------------------------------------
# Stage `encoders`
# -------------------------------------------------------------------------------------------
VIEW_TENSORS = ["rgb", "depth", "class_map", "colour_map", "room_map", "free"]


class ClipTexts:
    """Phrases -> CLIP token ids (77, padded with 0, truncated keeping the end token, as vln's
    TextTokenizer), with the synthetic CLIP tokenizer build_models.py writes."""

    def __init__(self):
        import tokenizers
        tj, _ = M.tokenizer_json("clip")
        self.tok = tokenizers.Tokenizer.from_str(json.dumps(tj))
        self.cache = {}

    def ids(self, texts, full=False):
        """(n, 77) ids, or (full=False) cut after the last end token (ClipText gives the same
        features for the shorter input, at a fraction of the compute)."""
        out = np.zeros((len(texts), 77), np.int64)
        for i, t in enumerate(texts):
            if t not in self.cache:
                ids = self.tok.encode(t).ids
                if len(ids) > 77:
                    ids = ids[:76] + [ids[-1]]
                self.cache[t] = ids
            ids = self.cache[t]
            out[i, :len(ids)] = ids
        if not full:
            out = out[:, :max(len(self.cache[t]) for t in texts)]
        return torch.from_numpy(out)


PREFIX = ["", "the ", "a ", "walk to the ", "go past the ", "stop at the ", "turn left at the ", "you see the "]


def phrase_texts(rng, concepts, vis_rows, extra_neg):
    """Texts for a batch of views: one per view with something visible (a concept, or two
    concepts joined), plus `extra_neg` random single concepts. Returns (texts, concept lists);
    a text's positives are the views that show all its concepts."""
    c = concepts
    texts, groups = [], []
    kinds = {"pair": 0.45, "class": 0.35, "room": 0.2}
    for row in vis_rows:
        ids = np.nonzero(row)[0]
        if len(ids) == 0:
            continue
        w = np.array([kinds[c.kind[i]] for i in ids])
        a = int(rng.choice(ids, p=w / w.sum()))
        objs = [i for i in ids if c.kind[i] != "room" and i != a]
        rooms = [i for i in ids if c.kind[i] == "room"]
        u = rng.random()
        if u < 0.15 and objs and c.kind[a] != "room":
            b = int(rng.choice(objs))
            texts.append(f"the {c.phrases[a]} and the {c.phrases[b]}")
            groups.append([a, b])
        elif u < 0.25 and rooms and c.kind[a] != "room":
            r = int(rng.choice(rooms))
            texts.append(f"the {c.phrases[a]} in the {c.phrases[r]}")
            groups.append([a, r])
        else:
            texts.append(PREFIX[int(rng.integers(len(PREFIX)))] + c.phrases[a])
            groups.append([a])
    for i in rng.choice(c.n, size=min(extra_neg, c.n), replace=False):
        texts.append(PREFIX[int(rng.integers(len(PREFIX)))] + c.phrases[int(i)])
        groups.append([int(i)])
    return texts, groups


def positives(vis_rows, groups):
    P = np.ones((len(vis_rows), len(groups)), bool)
    for j, g in enumerate(groups):
        for ci in g:
            P[:, j] &= vis_rows[:, ci]
    return torch.from_numpy(P)


def soft_ce(logits, pos):
    """Mean over rows with a positive of CE against the uniform distribution on its positives."""
    has = pos.any(1)
    if not bool(has.any()):
        return logits.sum() * 0.0
    t = pos[has].float()
    t = t / t.sum(1, keepdim=True)
    return -(t * F.log_softmax(logits[has], 1)).sum(1).mean()


class ViewBatch:
    """One batch of views (indices into the shard's P x 12), preprocessed once for every encoder."""

    def __init__(self, arr, stats, vis, idx, rng, augment):
        p, v = idx // 12, idx % 12
        flip = (rng.random(len(idx)) < 0.5) if augment else np.zeros(len(idx), bool)

        def take(name):
            x = arr[name][p, v]
            if flip.any():
                x = x.copy()
                x[flip] = x[flip][:, :, ::-1] if x.ndim >= 3 else x[flip]
            return x
        rgb = take("rgb").astype(np.float32) / np.float32(255.0)
        if augment:  # modest brightness change; the palette's hues stay
            rgb = np.clip(rgb * rng.uniform(0.9, 1.1, (len(idx), 1, 1, 1)).astype(np.float32), 0, 1)
        self.clip = torch.from_numpy(np.ascontiguousarray(np.moveaxis((rgb - D.CLIP_MEAN) / D.CLIP_STD, -1, 1)))
        self.imnet = torch.from_numpy(np.ascontiguousarray(np.moveaxis((rgb - D.IMAGENET_MEAN) / D.IMAGENET_STD, -1, 1)))
        self.depth = torch.from_numpy(D.depth_normalise(take("depth")))
        free = arr["free"][p, v].astype(np.float32)
        free[flip] = free[flip][:, ::-1]  # free directions run left to right: a mirror reverses them
        self.free = torch.from_numpy(np.ascontiguousarray(free) / 10.0)
        self.class_map = torch.from_numpy(np.ascontiguousarray(take("class_map")).astype(np.int64))
        cc, kk, rr, _ = stats
        self.shares = torch.from_numpy(np.concatenate([cc[idx], kk[idx], rr[idx]], 1))
        self.vis = vis[idx]
        self.n = len(idx)


def semantic_target(class_map, n_classes):
    """(B,56,56) class map -> (B, C+2, 14, 14) soft per-cell class histogram: 0 structure,
    1..C the object classes, C+1 nothing."""
    cm = torch.where(class_map == 255, torch.full_like(class_map, n_classes + 1), class_map.clamp(max=n_classes + 1))
    oh = F.one_hot(cm, n_classes + 2).permute(0, 3, 1, 2).float()
    return F.avg_pool2d(oh, 4)


class EncoderHeads(nn.Module):
    """The encoders' training tasks (dropped at export)."""

    def __init__(self, n_shares, n_classes):
        super().__init__()
        self.logit_scale = nn.Parameter(torch.tensor(math.log(1 / 0.07)))
        self.dino = nn.Sequential(nn.Linear(768, 256), nn.ReLU(), nn.Linear(256, n_shares + 16))
        self.sem = nn.Conv2d(64, n_classes + 2, 1)
        self.free = nn.Sequential(nn.Linear(2048, 128), nn.ReLU(), nn.Linear(128, 16))
        self.coarse = nn.Conv2d(128, 16, 1)  # 4 x 4 cells x (4 x 4 sub-cells): a 16 x 16 depth map


def clip_loss(clip_image, clip_text, heads, texts, b, rng, concepts):
    img = clip_image(b.clip)
    words, groups = phrase_texts(rng, concepts, b.vis, extra_neg=max(4, b.n // 2))
    txt = clip_text(texts.ids(words))
    pos = positives(b.vis, groups)
    logits = heads.logit_scale.exp().clamp(max=100) * img @ txt.t()
    loss = 0.5 * (soft_ce(logits, pos) + soft_ce(logits.t(), pos.t()))
    with torch.no_grad():
        top = logits.argmax(1)
        rows = pos.any(1)
        acc = pos[torch.arange(b.n), top][rows].float().mean() if bool(rows.any()) else torch.tensor(float("nan"))
    return loss, {"loss": loss.item(), "i2t_acc": acc.item()}


def dino_loss(dino, heads, b):
    out = heads.dino(dino(b.imnet))
    target = torch.cat([b.shares.sqrt(), b.free], 1)
    loss = 10 * F.mse_loss(torch.sigmoid(out), target)
    return loss, {"loss": loss.item()}


def sem_loss(sem, heads, b, n_classes):
    logits = heads.sem(sem(b.imnet))
    t = semantic_target(b.class_map, n_classes)
    loss = -(t * F.log_softmax(logits, 1)).sum(1).mean()
    acc = (logits.argmax(1) == t.argmax(1)).float().mean()
    return loss, {"loss": loss.item(), "cell_acc": acc.item()}


def depth_loss(enc, heads, b):
    f = enc(b.depth)
    free = heads.free(f.flatten(1))
    coarse = F.pixel_shuffle(heads.coarse(f), 4)  # (B,1,16,16)
    tgt = F.avg_pool2d(b.depth.permute(0, 3, 1, 2), 16)
    l_free = F.l1_loss(free, b.free)
    loss = l_free + F.l1_loss(coarse, tgt)
    return loss, {"loss": loss.item(), "free_l1_m": 10 * l_free.item()}


def load_views(path, concepts=None):
    arr, meta = D.read_shard(path, VIEW_TENSORS + ["room", "profile", "wp_target"])
    D.validate_views(arr, meta, path)
    c = D.Concepts(meta["classes"], meta["colours"], meta["rooms"])
    if concepts is not None and not concepts.same(c):
        raise D.DataError(f"{path}: classes/colours/rooms differ from the first views shard's")
    stats = D.view_stats(arr["class_map"], arr["colour_map"], arr["room_map"], c)
    vis = D.visible_concepts(stats[0], stats[2], stats[3], c)
    return arr, c, stats, vis


def subset(arr, stats, vis, idx):
    """A fixed sample of views (P' x 12 from the panoramas of idx) for validation."""
    p = np.unique(idx // 12)
    sub = {k: arr[k][p] for k in VIEW_TENSORS}
    ix = np.concatenate([np.arange(12) + 12 * k for k in range(len(p))])
    orig = np.concatenate([np.arange(12) + 12 * q for q in p])
    return sub, tuple(s[orig] for s in stats), vis[orig], ix


def hold_out_last(shards, what, folder, how):
    """(training shards, held-out shards): the last shard in name order is held out when there
    are two or more; no shard at all is an error naming the folder."""
    if not shards:
        raise D.DataError(f"no {what} shards in {folder} (docs/training.md: {how})")
    return (shards[:-1], shards[-1:]) if len(shards) > 1 else (shards, [])


def stage_encoders(cfg):
    st = Stage(cfg, "encoders")
    shards = D.views_shards(cfg.root)
    train_shards, val_shards = hold_out_last(shards, "views", cfg.root / "views", "the Rust recorder writes them")
    say(f"train[encoders]: {len(train_shards)} training shards, validation on {[p.name for p in val_shards] or 'none (a single shard)'}")
    _, concepts, _, _ = load_views(shards[0])
    n_classes = concepts.C
    mods = {s: st.build(s) for s in ("clip_image", "clip_text", "dinov2", "semantic_encoder", "depth_encoder")}
    heads = EncoderHeads(concepts.C + concepts.K + concepts.R, n_classes)
    texts = ClipTexts()
    groups = {  # trained unit: (modules, head parameters, lr, budget)
        "clip": (["clip_image", "clip_text"], [heads.logit_scale], cfg.lr("cnn") * 0.5, cfg.budget("clip")),
        "dinov2": (["dinov2"], list(heads.dino.parameters()), cfg.lr("cnn") * 0.5, cfg.budget("dinov2")),
        "semantic_encoder": (["semantic_encoder"], list(heads.sem.parameters()), cfg.lr("cnn"), cfg.budget("semantic_encoder")),
        "depth_encoder": (["depth_encoder"], list(heads.free.parameters()) + list(heads.coarse.parameters()),
                          cfg.lr("cnn"), cfg.budget("depth_encoder")),
    }
    opt, sched, params = {}, {}, {}
    for g, (ms, hp, lr, n) in groups.items():
        params[g] = [p for m in ms for p in mods[m].parameters()] + hp
        opt[g] = adamw(params[g], lr)
        sched[g] = Schedule(opt[g], n, lr)
    losses = {"clip": lambda b: clip_loss(mods["clip_image"], mods["clip_text"], heads, texts, b, st.rng, concepts),
              "dinov2": lambda b: dino_loss(mods["dinov2"], heads, b),
              "semantic_encoder": lambda b: sem_loss(mods["semantic_encoder"], heads, b, n_classes),
              "depth_encoder": lambda b: depth_loss(mods["depth_encoder"], heads, b)}
    val = None
    if val_shards:
        arr, _, stats, vis = load_views(val_shards[0], concepts)
        pick = st.rng.choice(arr["rgb"].shape[0] * 12, size=min(cfg.val_views, arr["rgb"].shape[0] * 12), replace=False)
        val = subset(arr, stats, vis, pick)
        del arr
    best = {g: float("inf") for g in groups}
    steps = {g: 0 for g in groups}

    def evaluate(g):
        ms = groups[g][0]
        for m in ms:
            mods[m].eval()
        heads.eval()
        vrng = np.random.default_rng(1234)
        sub, stats, vis, ix = val
        tot, n, extra = 0.0, 0, {}
        with torch.no_grad():
            for k in range(0, len(ix), cfg.batch("views")):
                b = ViewBatch(sub, stats, vis, ix[k:k + cfg.batch("views")], vrng, augment=False)
                loss, info = losses[g](b)
                tot += loss.item() * b.n
                n += b.n
                for kk, vv in info.items():
                    if kk != "loss" and not math.isnan(vv):
                        extra.setdefault(kk, []).append(vv)
        for m in ms:
            mods[m].train()
        heads.train()
        return tot / max(n, 1), {k: float(np.mean(v)) for k, v in extra.items()}

    def checkpoint(g, metric, last=False):
        for m in groups[g][0]:
            st.save("shared", m, mods[m], {"step": steps[g], "val_loss": metric, "task": g}, heads=heads, last=last)

    for m in mods.values():
        m.train()
    epoch = 0
    while any(steps[g] < groups[g][3] for g in groups):
        for path in [train_shards[i] for i in st.rng.permutation(len(train_shards))]:
            arr, _, stats, vis = load_views(path, concepts)
            order = st.rng.permutation(arr["rgb"].shape[0] * 12)
            for k in range(0, len(order), cfg.batch("views")):
                active = [g for g in groups if steps[g] < groups[g][3]]
                if not active:
                    break
                b = ViewBatch(arr, stats, vis, order[k:k + cfg.batch("views")], st.rng, augment=True)
                for g in active:
                    with st.timer(g):
                        sched[g].step(steps[g])
                        loss, info = losses[g](b)
                        opt[g].zero_grad(set_to_none=True)
                        loss.backward()
                        clip_grads(params[g])
                        opt[g].step()
                    steps[g] += 1
                    st.log(g, steps[g], "train", epoch=epoch, **info)
                    if steps[g] % cfg.every == 0 or steps[g] == groups[g][3]:
                        if val is not None:
                            vl, vinfo = evaluate(g)
                            st.log(g, steps[g], "val", loss=vl, **vinfo)
                            say(f"train[encoders]: {g} step {steps[g]}/{groups[g][3]} val loss {vl:.4f} {vinfo}")
                            if vl < best[g]:
                                best[g] = vl
                                checkpoint(g, vl)
                        else:
                            checkpoint(g, info["loss"])
                        if steps[g] == groups[g][3]:
                            checkpoint(g, best[g] if val is not None else info["loss"], last=True)
            del arr
        epoch += 1
    # E_l on the chosen CLIP towers
    clip_image, _ = M.load_ckpt(ckpt_path(cfg.ckpt, "shared", "clip_image"))
    clip_text, _ = M.load_ckpt(ckpt_path(cfg.ckpt, "shared", "clip_text"))
    with st.timer("landmark_scorer"):
        train_landmark_scorer(st, clip_image.eval(), clip_text.eval(), texts, concepts, train_shards, val_shards)
    modules_s = {"clip_image": st.timer.total.get("clip", 0) , "clip_text": st.timer.total.get("clip", 0),
                 "dinov2": st.timer.total.get("dinov2", 0), "semantic_encoder": st.timer.total.get("semantic_encoder", 0),
                 "depth_encoder": st.timer.total.get("depth_encoder", 0),
                 "landmark_scorer": st.timer.total.get("landmark_scorer", 0)}
    return st.finish(modules_s, extra={"note": "clip_image and clip_text train jointly (one contrastive loss): both "
                                       "carry the pair's time; other modules' times are their own steps; the rest "
                                       "of the total is data loading and preprocessing",
                                       "steps": steps})


# -------------------------------------------------------------------------------------------
# landmark_scorer (FILD-Nav's E_l): a proxy task on the views shards
# -------------------------------------------------------------------------------------------
INSTRUCTION = ["walk past the {a} and stop at the {b}", "go to the {a}, then turn left at the {b}",
               "exit past the {a} and wait near the {b}", "turn right at the {a} and stop by the {b}",
               "walk straight to the {a}", "enter the {b} and stop next to the {a}"]


def panorama_features(clip_image, arr, bs=48):
    """F_O of each panorama (landmarks.rs panorama_feature: mean of the L2-normalised view
    features) from the CLIP tower."""
    P = arr["rgb"].shape[0]
    out = np.zeros((P, 512), np.float32)
    flat = arr["rgb"].reshape(P * 12, 224, 224, 3)
    feats = np.zeros((P * 12, 512), np.float32)
    with torch.no_grad():
        for k in range(0, P * 12, bs):
            feats[k:k + bs] = clip_image(torch.from_numpy(D.clip_normalise(flat[k:k + bs]))).numpy()
    f = feats.reshape(P, 12, 512)
    f = f / np.maximum(np.linalg.norm(f, axis=-1, keepdims=True), 1e-12)
    out[:] = f.mean(1)
    return out


def landmark_samples(rng, vis_pano, concepts, n, K=6):
    """n samples: (panorama, instruction text, K landmark concept ids, labels). The primary
    landmark (k = 0) is in the panorama half of the time; the others (the co-occurring ones)
    are drawn from what it shows and what it does not; labels: shown or not."""
    P = vis_pano.shape[0]
    out = []
    for _ in range(n):
        p = int(rng.integers(P))
        vis = np.nonzero(vis_pano[p])[0]
        hid = np.nonzero(~vis_pano[p])[0]
        ids = []
        for k in range(K):
            want = rng.random() < 0.5
            pool = vis if (want and len(vis)) or not len(hid) else hid
            ids.append(int(rng.choice(pool)))
        other = int(rng.integers(concepts.n))
        t = INSTRUCTION[int(rng.integers(len(INSTRUCTION)))].format(a=concepts.phrases[ids[0]], b=concepts.phrases[other])
        out.append((p, t, ids, vis_pano[p, ids].astype(np.float32)))
    return out


def text_features(clip_text, texts, words, bs=128):
    feats = []
    with torch.no_grad():
        for k in range(0, len(words), bs):
            feats.append(clip_text(texts.ids(words[k:k + bs])))
    return torch.cat(feats) if feats else torch.zeros(0, 512)


class ScorerHead(nn.Module):
    def __init__(self):
        super().__init__()
        self.a = nn.Parameter(torch.tensor(5.0))
        self.b = nn.Parameter(torch.tensor(0.0))


def train_landmark_scorer(st, clip_image, clip_text, texts, concepts, train_shards, val_shards):
    cfg = st.cfg
    n_pano = cfg.budget("landmark_panoramas")
    fo, vis = [], []
    for path in train_shards:
        if sum(len(f) for f in fo) >= n_pano:
            break
        arr, _, _, v = load_views(path, concepts)
        take = min(arr["rgb"].shape[0], n_pano - sum(len(f) for f in fo))
        fo.append(panorama_features(clip_image, {"rgb": arr["rgb"][:take]}))
        vis.append(v.reshape(-1, 12, concepts.n)[:take].any(1))
        del arr
    fo, vis = np.concatenate(fo), np.concatenate(vis)
    concept_feats = text_features(clip_text, texts, concepts.phrases)
    val = None
    if val_shards:
        arr, _, _, v = load_views(val_shards[0], concepts)
        take = min(arr["rgb"].shape[0], cfg.val_panoramas)
        vfo = panorama_features(clip_image, {"rgb": arr["rgb"][:take]})
        vvis = v.reshape(-1, 12, concepts.n)[:take].any(1)
        val = (vfo, landmark_samples(np.random.default_rng(99), vvis, concepts, max(8, 4 * take)))
        del arr
    scorer = st.build("landmark_scorer")
    head = ScorerHead()
    params = list(scorer.parameters()) + list(head.parameters())
    opt = adamw(params, cfg.lr("transformer"))
    total = cfg.budget("landmark_scorer")
    sched = Schedule(opt, total, cfg.lr("transformer"))
    bs = cfg.batch("landmark")

    def run(samples, feats_o):
        words = [s[1] for s in samples]
        tf = text_features(clip_text, texts, words)
        img = torch.from_numpy(feats_o[[s[0] for s in samples]])
        lm = concept_feats[torch.tensor([s[2] for s in samples])]
        y = torch.from_numpy(np.stack([s[3] for s in samples]))
        _, scores = scorer(tf, img, lm)
        z = head.a * scores + head.b
        loss = F.binary_cross_entropy_with_logits(z, y)
        acc = ((z > 0).float() == y).float().mean()
        return loss, acc, scores, y

    best = float("inf")
    for i in range(total):
        sched.step(i)
        samples = landmark_samples(st.rng, vis, concepts, bs)
        loss, acc, _, _ = run(samples, fo)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        clip_grads(params)
        opt.step()
        st.log("landmark_scorer", i + 1, "train", loss=loss.item(), acc=acc.item())
        if (i + 1) % cfg.every == 0 or i + 1 == total:
            if val is not None:
                scorer.eval()
                with torch.no_grad():
                    vl, va, s, y = run(val[1], val[0])
                gap = (s[y > 0].mean() - s[y == 0].mean()).item() if bool((y > 0).any() and (y == 0).any()) else float("nan")
                scorer.train()
                st.log("landmark_scorer", i + 1, "val", loss=vl.item(), acc=va.item(), score_gap=gap)
                say(f"train[encoders]: landmark_scorer step {i + 1}/{total} val loss {vl.item():.4f} acc {va.item():.3f} "
                    f"cos gap (shown - not shown) {gap:.3f}")
                if vl.item() < best:
                    best = vl.item()
                    st.save("shared", "landmark_scorer", scorer, {"step": i + 1, "val_loss": best}, heads=head)
            else:
                st.save("shared", "landmark_scorer", scorer, {"step": i + 1, "train_loss": loss.item()}, heads=head)
    st.save("shared", "landmark_scorer", scorer, {"step": total, "val_loss": best}, heads=head, last=True)


# -------------------------------------------------------------------------------------------
# Stages `waypoints` (waypoint_predictor, waypoint shards) and `fild_waypoints` (FILD-Nav's two
# predictors, the waypoint features of the round-0 step shards)
# -------------------------------------------------------------------------------------------
def load_waypoints(path):
    arr, meta = D.read_shard(path, ["depth_features", "wp_target"])
    D.validate_waypoints(arr, meta, path)
    return arr, D.raw_from_rolled(D.gaussian_heatmap(arr["wp_target"]))


def load_step_waypoints(path):
    arr = D.read_step_waypoints(path)
    return arr, D.raw_from_rolled(D.gaussian_heatmap(arr["wp_target"]))


def waypoint_loss(logits, heat):
    """BCE against the Gaussian heatmap plus the softmax cross-entropy over all 1440 cells
    against the normalised heatmap (vln ranks cells by that softmax before its NMS)."""
    bce = F.binary_cross_entropy_with_logits(logits, heat, pos_weight=torch.tensor(5.0))
    flat = heat.flatten(1)
    has = flat.sum(1) > 0
    ce = torch.tensor(0.0)
    if bool(has.any()):
        q = flat[has] / flat[has].sum(1, keepdim=True)
        ce = -(q * F.log_softmax(logits.flatten(1)[has], 1)).sum(1).mean()
    return bce + 0.2 * ce


def wp_inputs(stem, arr, idx):
    d = torch.from_numpy(arr["depth_features"][idx].astype(np.float32))
    if stem == "waypoint_predictor":
        return (d,)
    r = torch.from_numpy(arr["rgb_dino"][idx].astype(np.float32))
    if stem == "fild_waypoint_predictor_rgbd":
        return (r, d)
    return (r, d, torch.from_numpy(arr["landmark"][idx].astype(np.float32)))


def train_waypoint_predictors(st, set_, stems, train_paths, load, val):
    """The predictors `stems` on the same batches (the shards of train_paths in a seeded order,
    panoramas shuffled within each) for the `waypoints` budget; each keeps its checkpoint with
    the lowest held-out loss (`val`: (arrays, heatmaps) or None: the last one)."""
    cfg = st.cfg
    mods = {s: st.build(s) for s in stems}
    total = cfg.budget("waypoints")
    opt = {s: adamw(m.parameters(), cfg.lr("transformer")) for s, m in mods.items()}
    sched = {s: Schedule(opt[s], total, cfg.lr("transformer")) for s in mods}
    best = {s: float("inf") for s in mods}
    step = 0
    bs = cfg.batch("waypoints")

    def evaluate(stem):
        m = mods[stem].eval()
        arr, heat = val
        losses, logits = [], []
        with torch.no_grad():
            for k in range(0, len(heat), bs):
                idx = np.arange(k, min(k + bs, len(heat)))
                lg = m(*wp_inputs(stem, arr, idx))
                losses.append(waypoint_loss(lg, torch.from_numpy(heat[idx])).item() * len(idx))
                logits.append(lg.numpy())
        m.train()
        tp, npred, gh, ngt = D.waypoint_scores(np.concatenate(logits), D.raw_from_rolled(arr["wp_target"]) > 0)
        return sum(losses) / len(heat), tp / max(npred, 1), gh / max(ngt, 1)

    for m in mods.values():
        m.train()
    epoch = 0
    while step < total:
        for path in [train_paths[i] for i in st.rng.permutation(len(train_paths))]:
            arr, heat = load(path)
            order = st.rng.permutation(arr["wp_target"].shape[0])
            for k in range(0, len(order), bs):
                if step >= total:
                    break
                idx = np.sort(order[k:k + bs])
                h = torch.from_numpy(heat[idx])
                for s, m in mods.items():
                    with st.timer(s):
                        sched[s].step(step)
                        loss = waypoint_loss(m(*wp_inputs(s, arr, idx)), h)
                        opt[s].zero_grad(set_to_none=True)
                        loss.backward()
                        clip_grads(m.parameters())
                        opt[s].step()
                    st.log(s, step + 1, "train", loss=loss.item(), epoch=epoch)
                step += 1
                if step % cfg.every == 0 or step == total:
                    for s, m in mods.items():
                        if val is not None:
                            vl, prec, rec = evaluate(s)
                            st.log(s, step, "val", loss=vl, peak_precision=prec, gt_recall=rec)
                            say(f"train[{st.name}]: {s} step {step}/{total} val loss {vl:.4f} "
                                f"peak precision {prec:.3f} recall {rec:.3f}")
                            if vl < best[s]:
                                best[s] = vl
                                st.save(set_, s, m, {"step": step, "val_loss": vl, "peak_precision": prec, "gt_recall": rec})
                        else:
                            st.save(set_, s, m, {"step": step})
            del arr
        epoch += 1
    for s, m in mods.items():
        st.save(set_, s, m, {"step": step, "val_loss_best": best[s]}, last=True)
    return mods, step


def stage_waypoints(cfg):
    """waypoint_predictor (set etpnav) on the waypoint shards; the last shard is held out."""
    st = Stage(cfg, "waypoints")
    shards = D.waypoint_shards(cfg.root)
    train_shards, val_shards = hold_out_last(shards, "waypoint", cfg.root / "waypoints", "vln records them with the trained encoders")
    say(f"train[waypoints]: waypoint_predictor on {len(train_shards)} shards, held out: {[p.name for p in val_shards] or 'none'}")
    val = None
    if val_shards:
        arr, heat = load_waypoints(val_shards[0])
        k = min(cfg.val_panoramas, arr["wp_target"].shape[0])
        val = ({n: x[:k] for n, x in arr.items()}, heat[:k])
    mods, steps = train_waypoint_predictors(st, "etpnav", ["waypoint_predictor"], train_shards, load_waypoints, val)
    return st.finish({s: st.timer.total.get(s, 0.0) for s in mods}, extra={"steps": steps, "held_out": [str(p) for p in val_shards]})


def round0_step_shards(cfg):
    """(train paths, val_seen paths) of the round-0 step shards (the teacher-forced ones, which
    carry FILD-Nav's waypoint features); val_unseen is never listed."""
    by = D.step_shards(cfg.root) if (cfg.root / "steps").is_dir() else {}
    train = [p for d in sorted(by) if "train" in d for p in by[d].get(0, [])]
    val = [p for d in sorted(by) if "val_seen" in d for p in by[d].get(0, [])]
    return train, val


def stage_fild_waypoints(cfg):
    """fild_waypoint_predictor (with F_U) and fild_waypoint_predictor_rgbd (set fild) on the
    same batches of the round-0 step shards' wp_depth / wp_dino / wp_landmark / wp_target;
    checkpoints chosen on the val_seen round-0 step shards' held-out loss."""
    st = Stage(cfg, "fild_waypoints")
    train, val_paths = round0_step_shards(cfg)
    if not train:
        raise D.DataError(f"no round-0 training step shards in {cfg.root / 'steps'} (FILD-Nav's waypoint predictors "
                          f"train on `vln train-data steps --policy oracle --waypoint-features`)")
    say(f"train[fild_waypoints]: {len(train)} round-0 training step shards, validation on {[p.name for p in val_paths] or 'none'}")
    val = None
    if val_paths:
        parts = [load_step_waypoints(p) for p in val_paths]
        arr = {k: np.concatenate([x[0][k] for x in parts]) for k in parts[0][0]}
        heat = np.concatenate([x[1] for x in parts])
        pick = np.sort(np.random.default_rng(cfg.seed + 5).permutation(len(heat))[:cfg.val_panoramas])
        val = ({k: x[pick] for k, x in arr.items()}, heat[pick])
    stems = ["fild_waypoint_predictor", "fild_waypoint_predictor_rgbd"]
    mods, steps = train_waypoint_predictors(st, "fild", stems, train, load_step_waypoints, val)
    return st.finish({s: st.timer.total.get(s, 0.0) for s in mods},
                     extra={"steps": steps, "train_shards": [str(p) for p in train], "val_shards": [str(p) for p in val_paths]})


# -------------------------------------------------------------------------------------------
# Stage `planner`
# -------------------------------------------------------------------------------------------
PAD = {"r2r": 0, "rxr": 1}  # the synthetic tokenizers' pad ids ([PAD], <pad>)


def task_of(dataset):
    return "rxr" if dataset.startswith("rxr") else "r2r"


def to_t(b):
    out = {}
    for k, v in b.items():
        if isinstance(v, np.ndarray):
            out[k] = torch.from_numpy(v)
        elif isinstance(v, tuple):
            out[k] = tuple(torch.from_numpy(x) for x in v)
        else:
            out[k] = v
    return out


def compose(src, comp, rows, width):
    """Node features: rows x width zeros plus the weighted source rows (index_add)."""
    tgt, s, w = comp
    out = torch.zeros(rows, width, dtype=src.dtype)
    return out.index_add(0, tgt, src[s] * w[:, None])


class PlannerNet:
    """The ETPNav path: text encoders, panorama encoder, planner (any may be frozen)."""

    def __init__(self, text, pano, planner):
        self.text, self.pano, self.planner = text, pano, planner

    def txt(self, b, task):
        return self.text[task](b["ids"], b["ids_mask"])

    def text_side(self, planner, txt, b):
        kvs, tadd = planner.text_side(txt, b["ids_mask"])
        e = b["step_ep"]
        return [(k[e], v[e]) for k, v in kvs], tadd[e]

    def node_features(self, b):
        S, N, L = b["S"], b["N"], b["L"]
        pano = self.pano(b["tok_rgb"], b["tok_depth"], b["tok_angle"], b["tok_type"], b["tok_len"])
        return compose(pano.reshape(S * L, -1), b["comp"], S * N, pano.shape[-1]).reshape(S, N, -1)

    @staticmethod
    def logits(planner, kvs, tadd, b, img, landmark=None):
        lg = planner.graph_logits(kvs, tadd, b["gmap_step_ids"], img, b["gmap_pos_fts"], b["gmap_masks"],
                                  b["gmap_pair_dists"], landmark)
        return planner.mask(lg, b["gmap_masks"], b["gmap_visited"])


def landmark_features(b):
    S, N = b["S"], b["N"]
    return compose(b["view_landmark"].reshape(S * 12, 512), b["vcomp"], S * N, 512).reshape(S, N, 512)


MVTOPO_SEM = {"mvtopo_fusion": "view_sem_max", "mvtopo_fusion_late_avg": "view_sem_avg",
              "mvtopo_fusion_early": "view_sem_max", "mvtopo_fusion_none": None}


def mvtopo_nodes(fusion, stem, pano, b):
    """MV-Topo's node features: the fusion per view (the pooled maps as 1 x 1 maps stand for the
    14 x 14 ones: exact for every variant, each pools first), the 12 view tokens through the
    MV-Topo panorama encoder, the view composition."""
    S, N = b["S"], b["N"]
    rgb = b["view_rgb"].reshape(S * 12, 512)
    depth = b["view_depth"].reshape(S * 12, 128, 1, 1)
    sem = MVTOPO_SEM[stem]
    args = (rgb, depth) if sem is None else (rgb, depth, b[sem].reshape(S * 12, 64, 1, 1))
    vis = fusion(*args).reshape(S, 12, 768)
    angle = torch.from_numpy(D.MVTOPO_ANGLES).expand(S, 12, 4)
    tok = pano(vis, angle, b["view_nav"], torch.full((S,), 12, dtype=torch.int64))
    return compose(tok.reshape(S * 12, -1), b["vcomp"], S * N, 768).reshape(S, N, 768)


def ce_acc(logits, label):
    loss = F.cross_entropy(logits, label)
    return loss, (logits.argmax(1) == label).float().mean()


def set_forward(kind, mods, fusion_stem=None):
    """The training forward of one planner set: (batch, task) -> (logits, label). Every module
    of the set is trained (end to end)."""
    text = {"r2r": mods["text_encoder"], "rxr": mods["text_encoder_rxr"]}
    if kind == "mvtopo":
        planner, fusion, mvpano = mods["planner"], mods[fusion_stem], mods["mvtopo_panorama_encoder"]
        net = PlannerNet(text, None, planner)

        def forward(b, t):
            kvs, tadd = net.text_side(planner, net.txt(b, t), b)
            return net.logits(planner, kvs, tadd, b, mvtopo_nodes(fusion, fusion_stem, mvpano, b)), b["label"]
        return forward
    planner = mods["fild_planner" if kind == "fild" else "planner"]
    net = PlannerNet(text, mods["panorama_encoder"], planner)

    def forward(b, t):
        kvs, tadd = net.text_side(planner, net.txt(b, t), b)
        lm = landmark_features(b) if kind == "fild" else None
        return net.logits(planner, kvs, tadd, b, net.node_features(b), lm), b["label"]
    return forward


def set_kind(name):
    return "mvtopo" if name.startswith("mv-topo") else name


def stage_planner(cfg):
    """Every planner set of models.PLANNER_SETS trained end to end (its text encoders, its
    panorama encoder or fusion + MV-Topo panorama encoder, its planner) on the same batch
    sequence, budget and seed: the sets step in lockstep, batch by batch, each from the same
    initial seed; each keeps the checkpoint with the best mean teacher-forced accuracy on the
    val_seen step shards. cfg.warm_start: start every set from its chosen checkpoint of the
    previous round (DAgger), else from the seeded initialisation."""
    st = Stage(cfg, "planner")
    by_ds = D.step_shards(cfg.root)
    if not by_ds:
        raise D.DataError(f"no step shards in {cfg.root / 'steps'} (docs/training.md: vln replays the training episodes)")
    train_ds = sorted(d for d in by_ds if "train" in d)
    val_ds = sorted(d for d in by_ds if "val_seen" in d)
    ignored = sorted(d for d in by_ds if d not in train_ds and d not in val_ds)
    if not train_ds:
        raise D.DataError(f"no training step shards (datasets found: {sorted(by_ds)})")
    rounds = set(cfg.rounds) if cfg.rounds else None
    sets = list(cfg.planner_sets or M.PLANNER_SETS)
    say(f"train[planner]: sets {sets}; training on {train_ds} (rounds {sorted(rounds) if rounds else 'all'}), "
        f"checkpoints chosen on {val_ds or 'nothing (no val_seen shards: the last checkpoint is kept)'} (same rounds); "
        f"not read: {ignored}; {'warm start from the previous checkpoints' if cfg.warm_start else 'seeded initialisation'}")
    train = {t: D.StepData([sh for d in train_ds if task_of(d) == t for sh in D.load_steps(by_ds[d], d, rounds)])
             for t in ("r2r", "rxr")}
    train = {t: v for t, v in train.items() if len(v)}
    val = {d: D.StepData(D.load_steps(by_ds[d], d, rounds)) for d in val_ds}
    val = {d: v for d, v in val.items() if len(v)}
    for t, v in train.items():
        say(f"train[planner]: {t}: {len(v)} episodes, {v.n_steps} planning steps")
    bs = cfg.batch("steps")
    total = cfg.budget("planner")
    # the same batch order for every set (the "same budget" of the variants)
    rng = np.random.default_rng(cfg.seed + 7)
    weights = np.array([train[t].n_steps for t in train], np.float64)
    plan = []  # (task, episodes)
    pools = {t: [] for t in train}
    for i in range(total):
        t = list(train)[int(rng.choice(len(train), p=weights / weights.sum()))]
        if not pools[t]:
            pools[t] = train[t].batches(rng, bs)
        plan.append((t, pools[t].pop()))
    notes = {}
    if "rxr" not in train:
        notes["text_encoder_rxr"] = "no rxr-ce training shards: text_encoder_rxr is untrained (random init)"
        say("train[planner]: NOTE " + notes["text_encoder_rxr"])
    WANT = ("tokens", "views", "landmark")
    val_batches = {d: [(task_of(d), to_t(D.make_batch(data, eps, PAD[task_of(d)], WANT)))
                       for eps in data.batches(np.random.default_rng(0), bs, shuffle=False)] for d, data in val.items()}

    # every set: its modules from the same seed (or its previous checkpoints), optimiser, forward
    runs = {}
    for name in sets:
        stems = M.PLANNER_SETS[name]
        seed_all(cfg.seed, cfg.threads)
        mods = {s: st.build(s) for s in stems}
        if cfg.warm_start:
            warm = [s for s in stems if s not in cfg.fresh]
            missing = [s for s in warm if not ckpt_path(cfg.ckpt, name, s).is_file()]
            if missing:
                raise D.DataError(f"--warm-start: no previous checkpoints {[str(ckpt_path(cfg.ckpt, name, s)) for s in missing]}")
            for s in warm:
                m, ck = M.load_ckpt(ckpt_path(cfg.ckpt, name, s))
                if ck["arch"] != st.archs[s]:
                    raise D.DataError(f"--warm-start: {ckpt_path(cfg.ckpt, name, s)} has architecture {ck['arch']}, "
                                      f"this run builds {st.archs[s]}")
                mods[s] = m
        params = [p for m in mods.values() for p in m.parameters()]
        opt = adamw(params, cfg.lr("planner"))
        fstem = next((s for s in stems if s in M.MVTOPO_FUSIONS), None)
        runs[name] = {"mods": mods, "params": params, "opt": opt, "sched": Schedule(opt, total, cfg.lr("planner")),
                      "forward": set_forward(set_kind(name), mods, fstem), "best": -1.0, "best_info": {}}
        for m in mods.values():
            m.train()
        say(f"train[planner]: set {name}: {', '.join(f'{s} {M.parameters(m):,}' for s, m in mods.items())} parameters")
    seed_all(cfg.seed, cfg.threads)

    def evaluate(run):
        for m in run["mods"].values():
            m.eval()
        accs = {}
        with torch.no_grad():
            for d, batches in val_batches.items():
                hit = cnt = 0
                for t, b in batches:
                    lg, label = run["forward"](b, t)
                    hit += int((lg.argmax(1) == label).sum())
                    cnt += len(label)
                accs[d] = hit / max(cnt, 1)
        for m in run["mods"].values():
            m.train()
        return accs

    def save(name, meta, last=False):
        for s, m in runs[name]["mods"].items():
            st.save(name, s, m, {**meta, **({"note": notes[s]} if s in notes else {})}, last=last)

    t_batches = 0.0
    for i, (task, eps) in enumerate(plan):
        t0 = time.perf_counter()
        b = to_t(D.make_batch(train[task], eps, PAD[task], WANT))
        t_batches += time.perf_counter() - t0
        for name, run in runs.items():
            with st.timer(name):
                run["sched"].step(i)
                out, label = run["forward"](b, task)
                loss, acc = ce_acc(out, label)
                run["opt"].zero_grad(set_to_none=True)
                loss.backward()
                clip_grads(run["params"])
                run["opt"].step()
            st.log(name, i + 1, "train", loss=loss.item(), acc=acc.item())
        if (i + 1) % cfg.every == 0 or i + 1 == len(plan):
            for name, run in runs.items():
                with st.timer(name + ".eval"):
                    accs = evaluate(run)
                mean = float(np.mean(list(accs.values()))) if accs else float("nan")
                vals = {f"acc_{d}": x for d, x in accs.items()}
                st.log(name, i + 1, "val", acc=mean, **vals)
                say(f"train[planner]: {name} step {i + 1}/{len(plan)} val_seen teacher-forced accuracy {mean:.4f} {vals}")
                if not np.isnan(mean) and mean > run["best"]:
                    run["best"], run["best_info"] = mean, {"step": i + 1, **vals}
                    save(name, {"step": i + 1, "val_seen_acc": mean, **vals})
                elif np.isnan(mean):
                    save(name, {"step": i + 1, "note_ckpt": "no val_seen shards: the latest checkpoint"})
    for name, run in runs.items():
        save(name, {"step": len(plan), "val_seen_acc_best": run["best"]}, last=True)
    summary = {name: {"val_seen_acc": (run["best"] if run["best"] >= 0 else None), **run["best_info"],
                      "train_s": round(st.timer.total.get(name, 0.0), 1), "eval_s": round(st.timer.total.get(name + ".eval", 0.0), 1),
                      "s_per_step": round(st.timer.total.get(name, 0.0) / max(1, len(plan)), 4),
                      "parameters": sum(M.parameters(m) for m in run["mods"].values())}
               for name, run in runs.items()}
    write_val_summary(cfg, summary, {"train_datasets": train_ds, "val_datasets": val_ds, "rounds": sorted(rounds) if rounds else "all",
                                     "steps": total, "seed": cfg.seed, "warm_start": cfg.warm_start, "lr": cfg.lr("planner"),
                                     "fresh": list(cfg.fresh), "arch_overrides": cfg.arch_overrides})
    for name, r in summary.items():
        say(f"train[planner]: {name}: best val_seen teacher-forced accuracy {r['val_seen_acc']} (step {r.get('step')}), "
            f"{r['s_per_step']:.3f} s per step")
    modules_s = {f"{name}/{s}": st.timer.total.get(name, 0.0) for name, run in runs.items() for s in run["mods"]}
    return st.finish(modules_s, {name: st.timer.total.get(name, 0.0) for name in runs}, extra={
        "note": "each set's modules train jointly (end to end) and carry the set's time; batches are built once per step "
                "for all sets (batch_s)", "batch_s": round(t_batches, 2), "sets": summary,
        "notes": notes, "train_datasets": train_ds, "val_datasets": val_ds, "not_read": ignored, "steps": total})


def write_val_summary(cfg, summary, info):
    """<logs>/planner_val_seen.json: per round (the stage tag) and set, the chosen checkpoint's
    val_seen teacher-forced accuracy."""
    path = cfg.logs / "planner_val_seen.json"
    data = json.loads(path.read_text()) if path.is_file() else {}
    data["planner" + cfg.tag] = {"sets": summary, **info}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2))


STAGES = {"encoders": stage_encoders, "waypoints": stage_waypoints, "fild_waypoints": stage_fild_waypoints,
          "planner": stage_planner}
