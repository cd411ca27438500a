#!/usr/bin/env python3
"""Build every module contract of docs/models.md as ONNX, with seeded weights (onnx + numpy only).

    python scripts/build_models.py --size tiny|reference|synthetic|all [--out models] [--broken]

  tiny       kilobytes, the real architectures with very small widths (tests)
  reference  the real architectures' sizes (ViT-B/32, CLIP text 12x512, DD-PPO ResNet-50, BERT
             9 layers, waypoint transformer 2 layers, cross-modal planner 4 layers, ...) so that
             benchmarks measure the real compute; random weights, so their outputs mean nothing
  synthetic  hand-set stand-ins that see the synthetic world (colour palette histograms, free
             space from depth); none of them is trained, see docs/models.md

Files: OUT/SIZE/<model>.onnx (metadata: vln.contract, vln.size, vln.parameters, vln.variant) and
<model>.tokenizer.json next to each text model. A stamp file skips a rebuild when nothing changed.
"""
import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import models_vocab as V  # noqa: E402
from models_graph import F32, I64, Graph, save  # noqa: E402

CLIP_MEAN = np.array([0.48145466, 0.4578275, 0.40821073], np.float32)
CLIP_STD = np.array([0.26862954, 0.26130258, 0.27577711], np.float32)
IMNET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMNET_STD = np.array([0.229, 0.224, 0.225], np.float32)

SIZES = {
    "tiny": dict(
        vit=dict(width=16, layers=1, heads=2, ff=32, patch=32),
        dino=dict(width=16, layers=1, heads=2, ff=32, patch=14),
        clip_txt=dict(width=16, layers=1, heads=2, ff=32),
        bert=dict(width=16, layers=1, heads=2, ff=32),
        ddppo=dict(base=2, groups=2, blocks=[1, 1, 1, 1]),
        rn18=dict(base=4, blocks=[1, 1, 1, 1]),
        wp=dict(width=16, layers=1, heads=2, ff=32),
        fild_wp=dict(width=24, layers=1, heads=12, ff=32),
        pano=dict(width=16, layers=1, heads=2, ff=32),
        planner=dict(width=16, layers=1, heads=2, ff=32),
        lmk=dict(width=16),
        rank=8,
        lseg=dict(width=16, layers=1, heads=2, ff=32, patch=16, head=8, out=28),
        ovl=dict(width=16, heads=2, ff=32, proj=16, state=16),
        ppo=dict(ch=[4, 4, 2], feat=16, emb=8, state=16),
        vel=dict(proj=16, emb=8, state=16),
        sam=dict(ch=[4, 4, 8], neck=8, blocks=1),
        bev=dict(width=4),
        mae=dict(width=16, layers=1, heads=2, ff=32),
    ),
    "reference": dict(
        vit=dict(width=768, layers=12, heads=12, ff=3072, patch=32),  # CLIP ViT-B/32
        dino=dict(width=768, layers=12, heads=12, ff=3072, patch=14),  # DINOv2 ViT-B/14
        clip_txt=dict(width=512, layers=12, heads=8, ff=2048),  # CLIP text tower
        bert=dict(width=768, layers=9, heads=12, ff=3072),  # ETPNav num_l_layers=9
        ddppo=dict(base=32, groups=16, blocks=[3, 4, 6, 3]),  # DD-PPO ResNet-50, GroupNorm
        rn18=dict(base=64, blocks=[2, 2, 2, 2]),  # ResNet-18 segmentation encoder
        wp=dict(width=768, layers=2, heads=12, ff=3072),  # CWP waypoint transformer
        fild_wp=dict(width=768, layers=3, heads=12, ff=3072),  # FILD-Nav: 3 layers, 12 heads
        pano=dict(width=768, layers=2, heads=12, ff=3072),  # ETPNav num_pano_layers=2
        planner=dict(width=768, layers=4, heads=12, ff=3072),  # ETPNav num_x_layers=4
        lmk=dict(width=512),
        rank=None,
        # LSeg's own backbone is ViT-L/16 + DPT; this is ViT-B/16 with a plain conv upsampling head
        lseg=dict(width=768, layers=12, heads=12, ff=3072, patch=16, head=256, out=112),
        ovl=dict(width=512, heads=8, ff=2048, proj=256, state=512),  # the paper gives no widths
        # DD-PPO's ResNet-50 + 2-layer LSTM would be 7M+ of encoder alone; habitat's SimpleCNN + GRU
        ppo=dict(ch=[32, 64, 32], feat=512, emb=32, state=512),
        vel=dict(proj=256, emb=32, state=512),
        # MobileSAM's TinyViT-5M as a conv stack of its stage widths (64, 128, 160) and its
        # 256-channel neck; the paper gives no U-Net or view-encoder widths: these are choices
        sam=dict(ch=[64, 128, 160], neck=256, blocks=2),
        bev=dict(width=32),
        mae=dict(width=384, layers=6, heads=6, ff=1536),
    ),
}

TOKENIZERS = {"bert": V.bert_tokenizer, "xlmr": V.xlmr_tokenizer, "clip": V.clip_tokenizer}


# ---------------------------------------------------------------------------------------------
# Real architectures (tiny and reference sizes)
# ---------------------------------------------------------------------------------------------
def vit_tokens(g, x, w, p):
    """Patch embedding of a 224 x 224 image, a class token in front and learned positions."""
    n_side = 224 // p
    t = g.conv(x, 3, w, p, stride=p, pad=0, gain=1.0)
    t = g.op("Transpose", [g.op("Reshape", [t, g.const([0, w, -1])])], perm=[0, 2, 1])
    cls = g.randn((1, 1, w), 0.02, "cls")
    shape = g.op("Concat", [g.batch_dim(x), g.const([1, w])], axis=0)
    t = g.op("Concat", [g.op("Expand", [cls, shape]), t], axis=1)
    return g.op("Add", [t, g.randn((1, n_side * n_side + 1, w), 0.02, "pos")])


def vit(g, x, c, out_dim, pooling):
    w, p = c["width"], c["patch"]
    t = vit_tokens(g, x, w, p)
    if pooling == "clip":
        t = g.layernorm(t, w)  # ln_pre
    for _ in range(c["layers"]):
        t = g.pre_ln_block(t, w, c["heads"], c["ff"], g.quick_gelu if pooling == "clip" else g.gelu,
                           layerscale=None if pooling == "clip" else 0.1)
    if pooling == "clip":
        tok = g.op("Squeeze", [g.op("Slice", [t, g.const([0]), g.const([1]), g.const([1])]), g.const([1])])
        return g.linear(g.layernorm(tok, w), w, out_dim, bias=False)
    t = g.layernorm(t, w)
    patches = g.op("Slice", [t, g.const([1]), g.const([1 << 30]), g.const([1])])
    y = g.op("ReduceMean", [patches, g.const([1])], keepdims=0)  # AP of Eq. 7, folded in
    return y if w == out_dim else g.linear(y, w, out_dim)


def build_clip_image(g, c):
    x = g.input("rgb", F32, ["N", 3, 224, 224])
    g.output(vit(g, x, c["vit"], 512, "clip"), "image_features", F32, ["N", 512])


def build_dinov2(g, c):
    x = g.input("rgb", F32, ["N", 3, 224, 224])
    g.output(vit(g, x, c["dino"], 768, "dino"), "image_features", F32, ["N", 768])


def build_clip_text(g, c, tok):
    cc, vocab = c["clip_txt"], tok["vocab_size"]
    w = cc["width"]
    ids = g.input("input_ids", I64, ["N", 77])
    t = g.op("Gather", [g.randn((vocab, w), 0.02, "tok"), ids])
    t = g.op("Add", [t, g.randn((77, w), 0.01, "pos")])
    causal = np.triu(np.full((77, 77), -1e9, np.float32), 1)
    for _ in range(cc["layers"]):
        t = g.pre_ln_block(t, w, cc["heads"], cc["ff"], g.quick_gelu, add_mask=g.fconst(causal))
    t = g.layernorm(t, w)
    # end token = highest id (CLIP's convention): one-hot of ArgMax, then a batched MatMul
    eot = g.op("ArgMax", [ids], axis=1, keepdims=1)
    pos = g.op("Unsqueeze", [g.op("Range", [g.const(0), g.const(77), g.const(1)]), g.const([0])])
    sel = g.op("Unsqueeze", [g.op("Cast", [g.op("Equal", [pos, eot])], to=F32), g.const([1])])
    pooled = g.op("Squeeze", [g.op("MatMul", [sel, t]), g.const([1])])
    g.output(g.linear(pooled, w, 512, bias=False), "text_features", F32, ["N", 512])


def build_text_encoder(g, c, tok):
    bc, vocab = c["bert"], tok["vocab_size"]
    w = bc["width"]
    ids = g.input("input_ids", I64, ["B", "T"])
    mask = g.input("attention_mask", I64, ["B", "T"])
    T = g.op("Squeeze", [g.dim(ids, 1), g.const([0])])
    pos = g.op("Gather", [g.randn((512, w), 0.02, "pos"), g.op("Range", [g.const(0), T, g.const(1)])])
    t = g.op("Add", [g.op("Gather", [g.randn((vocab, w), 0.02, "tok"), ids]), pos])
    t = g.op("Add", [t, g.randn((w,), 0.02, "type")])  # token type 0
    t = g.layernorm(t, w, 1e-12)
    am = g.mask_to_additive(mask)
    for _ in range(bc["layers"]):
        t = g.post_ln_block(t, w, bc["heads"], bc["ff"], am)
    if w != 768:
        t = g.linear(t, w, 768)
    g.output(t, "text_embeds", F32, ["B", "T", 768])


def neighbour_mask(n=12, k=1):
    m = np.full((n, n), -10000.0, np.float32)
    for i in range(n):
        for d in range(-k, k + 1):
            m[i, (i + d) % n] = 0.0
    return m


def waypoint_head(g, t, w, c):
    for _ in range(c["layers"]):
        t = g.post_ln_block(t, w, c["heads"], c["ff"], g.fconst(neighbour_mask()))
    t = g.linear(g.relu(g.linear(t, w, w // 2)), w // 2, 120)  # per view: 10 angles x 12 distances
    return g.op("Reshape", [t, g.const([0, 120, 12])])


def build_waypoint_predictor(g, c):
    wc = c["wp"]
    w = wc["width"]
    d = g.input("depth_features", F32, ["B", 12, 128, 4, 4])
    t = g.relu(g.linear(g.op("Reshape", [d, g.const([0, 12, 2048])]), 2048, w))  # visual_fc_depth
    g.output(waypoint_head(g, t, w, wc), "logits", F32, ["B", 120, 12])


def build_fild_waypoint_predictor(g, c, with_landmarks=True):
    wc = c["fild_wp"]
    w = wc["width"]
    rgb = g.input("rgb", F32, ["B", 12, 768])
    d = g.input("depth_features", F32, ["B", 12, 128, 4, 4])
    # Eq. 7: LN(Dropout(AP(F_RGB))) + LN(AP(F_D)) + LN(Dropout(MP(F_U))); AP of F_RGB is in the
    # DINOv2 export, MP of a per-view landmark vector is the identity; dropout is off at eval
    t = g.layernorm(g.linear(rgb, 768, w), w)
    dap = g.op("ReduceMean", [g.op("Reshape", [d, g.const([0, 12, 128, 16])]), g.const([3])], keepdims=0)
    t = g.op("Add", [t, g.layernorm(g.linear(dap, 128, w), w)])
    if with_landmarks:
        lm = g.input("landmark", F32, ["B", 12, 512])
        t = g.op("Add", [t, g.layernorm(g.linear(lm, 512, w), w)])
    g.output(waypoint_head(g, t, w, wc), "logits", F32, ["B", 120, 12])


def bottleneck(g, x, cin, planes, stride, groups):
    o = g.relu(g.groupnorm(g.conv(x, cin, planes, 1), planes, groups))
    o = g.relu(g.groupnorm(g.conv(o, planes, planes, 3, stride), planes, groups))
    o = g.groupnorm(g.conv(o, planes, planes * 4, 1), planes * 4, groups)
    if stride != 1 or cin != planes * 4:
        x = g.groupnorm(g.conv(x, cin, planes * 4, 1, stride, pad=0), planes * 4, groups)
    return g.relu(g.op("Add", [o, x]))


def build_depth_encoder(g, c):
    """DD-PPO ResNet-50 (habitat-baselines ResNetEncoder + VLN-CE compression to 128x4x4)."""
    rc = c["ddppo"]
    base, groups = rc["base"], rc["groups"]
    d = g.input("depth", F32, ["N", 256, 256, 1])
    x = g.op("Transpose", [d], perm=[0, 3, 1, 2])
    x = g.op("AveragePool", [x], kernel_shape=[2, 2], strides=[2, 2])  # ResNetEncoder halves the input
    x = g.relu(g.groupnorm(g.conv(x, 1, base, 7, 2, 3), base, groups))
    x = g.op("MaxPool", [x], kernel_shape=[3, 3], strides=[2, 2], pads=[1, 1, 1, 1])
    cin = base
    for i, n in enumerate(rc["blocks"]):
        planes = base * (2 ** i)
        for j in range(n):
            x = bottleneck(g, x, cin, planes, 2 if (j == 0 and i > 0) else 1, groups)
            cin = planes * 4
    x = g.relu(g.groupnorm(g.conv(x, cin, 128, 3), 128, 1))  # compression: round(2048/16) = 128
    g.output(x, "depth_features", F32, ["N", 128, 4, 4])


def basic_block(g, x, cin, planes, stride):
    o = g.relu(g.conv(x, cin, planes, 3, stride, bias=True))  # BatchNorm folded into conv bias
    o = g.conv(o, planes, planes, 3, bias=True, gain=1.0)
    if stride != 1 or cin != planes:
        x = g.conv(x, cin, planes, 1, stride, pad=0, bias=True, gain=1.0)
    return g.relu(g.op("Add", [o, x]))


def build_semantic_encoder(g, c):
    """ResNet-18 segmentation network's last feature layer at 1/16 resolution (64 x 14 x 14)."""
    rc = c["rn18"]
    base = rc["base"]
    x = g.input("rgb", F32, ["N", 3, 224, 224])
    x = g.relu(g.conv(x, 3, base, 7, 2, 3, bias=True))
    x = g.op("MaxPool", [x], kernel_shape=[3, 3], strides=[2, 2], pads=[1, 1, 1, 1])
    cin, feats = base, []
    for i, n in enumerate(rc["blocks"]):
        planes = base * (2 ** i)
        for j in range(n):
            x = basic_block(g, x, cin, planes, 2 if (j == 0 and i > 0) else 1)
            cin = planes
        feats.append((x, planes))
    (f3, c3), (f4, c4) = feats[2], feats[3]
    up = g.op("Resize", [g.conv(f4, c4, 64, 1, pad=0, bias=True), "", g.fconst([1, 1, 2, 2])], mode="nearest")
    y = g.op("Add", [up, g.conv(f3, c3, 64, 1, pad=0, bias=True)])  # skip connection
    y = g.relu(g.conv(y, 64, 64, 3, bias=True))
    g.output(y, "semantic_features", F32, ["N", 64, 14, 14])


def build_mvtopo_fusion(g, c, fusion="late", pool="max"):
    """MV-Topo Eq. 1-3: v = LN(Lin(Drop(AP(f_r)))) + LN(Lin(AP(f_d))) + LN(Lin(Drop(MP(f_s))))."""
    r = c["rank"]
    rgb = g.input("rgb", F32, ["N", 512])
    d = g.input("depth", F32, ["N", 128, 4, 4])
    dap = g.op("Flatten", [g.op("GlobalAveragePool", [d])], axis=1)
    v = g.layernorm(g.proj(dap, 128, 768, r), 768)
    pool_op = "GlobalMaxPool" if pool == "max" else "GlobalAveragePool"
    if fusion == "none":
        v = g.op("Add", [v, g.layernorm(g.proj(rgb, 512, 768, r), 768)])
    else:
        s = g.input("semantic", F32, ["N", 64, 14, 14])
        if fusion == "late":
            v = g.op("Add", [v, g.layernorm(g.proj(rgb, 512, 768, r), 768)])
            sp = g.op("Flatten", [g.op(pool_op, [s])], axis=1)
            v = g.op("Add", [v, g.layernorm(g.proj(sp, 64, 768, r), 768)])
        else:  # early: RGB (broadcast over the map) and semantic concatenated, then a conv
            shape = g.op("Concat", [g.batch_dim(rgb), g.const([512, 14, 14])], axis=0)
            rb = g.op("Expand", [g.op("Unsqueeze", [rgb, g.const([2, 3])]), shape])
            cout = 512 if r is None else r
            x = g.relu(g.conv(g.op("Concat", [rb, s], axis=1), 576, cout, 1, pad=0, bias=True))
            xp = g.op("Flatten", [g.op(pool_op, [x])], axis=1)
            v = g.op("Add", [v, g.layernorm(g.linear(xp, cout, 768), 768)])
    g.output(v, "visual", F32, ["N", 768])


def pano_tail(g, x, lengths, w, c, like):
    mask = g.seq_mask_from_lengths(lengths, like)
    x = g.layernorm(x, w, 1e-12)
    am = g.mask_to_additive(mask)
    for _ in range(c["layers"]):
        x = g.post_ln_block(x, w, c["heads"], c["ff"], am)
    if w != 768:
        x = g.linear(x, w, 768)
    return x


def pano_common(g, w):
    ang = g.input("angle", F32, ["B", "L", 4])
    nav = g.input("nav_types", I64, ["B", "L"])
    lengths = g.input("lengths", I64, ["B"])
    e = g.layernorm(g.linear(ang, 4, w), w, 1e-12)
    e = g.op("Add", [e, g.op("Gather", [g.randn((3, w), 0.02, "navtype"), nav])])
    return e, lengths


def build_panorama_encoder(g, c):
    pc = c["pano"]
    w = pc["width"]
    rgb = g.input("rgb", F32, ["B", "L", 512])
    dep = g.input("depth", F32, ["B", "L", 128])
    e, lengths = pano_common(g, w)
    x = g.op("Add", [g.layernorm(g.linear(rgb, 512, w), w, 1e-12), g.layernorm(g.linear(dep, 128, w), w, 1e-12)])
    x = g.op("Add", [x, e])
    g.output(pano_tail(g, x, lengths, w, pc, rgb), "pano_embeds", F32, ["B", "L", 768])


def build_mvtopo_panorama_encoder(g, c):
    pc = c["pano"]
    w = pc["width"]
    vis = g.input("visual", F32, ["B", "L", 768])
    e, lengths = pano_common(g, w)
    x = g.op("Add", [vis if w == 768 else g.linear(vis, 768, w), e])
    g.output(pano_tail(g, x, lengths, w, pc, vis), "pano_embeds", F32, ["B", "L", 768])


def planner_inputs(g):
    names = {}
    names["txt_embeds"] = g.input("txt_embeds", F32, ["B", "T", 768])
    names["txt_masks"] = g.input("txt_masks", I64, ["B", "T"])
    names["gmap_step_ids"] = g.input("gmap_step_ids", I64, ["B", "N"])
    names["gmap_img_embeds"] = g.input("gmap_img_embeds", F32, ["B", "N", 768])
    names["gmap_pos_fts"] = g.input("gmap_pos_fts", F32, ["B", "N", 7])
    names["gmap_masks"] = g.input("gmap_masks", I64, ["B", "N"])
    names["gmap_visited_masks"] = g.input("gmap_visited_masks", I64, ["B", "N"])
    names["gmap_pair_dists"] = g.input("gmap_pair_dists", F32, ["B", "N", "N"])
    return names


def mask_logits(g, logits, p):
    """ETPNav: visited nodes and padding get -inf (only ghosts and the stop node can win)."""
    bad = g.op("Or", [g.op("Cast", [p["gmap_visited_masks"]], to=9),
                      g.op("Not", [g.op("Cast", [p["gmap_masks"]], to=9)])])
    return g.op("Where", [bad, g.fconst(-np.inf), logits])


def build_planner(g, c, with_landmarks=False):
    """ETPNav's global (graph-aware cross-modal) branch: GraphLXRT layers with GASA, Eq. 9."""
    pc = c["planner"]
    w = pc["width"]
    p = planner_inputs(g)
    txt = p["txt_embeds"] if w == 768 else g.linear(p["txt_embeds"], 768, w)
    img = p["gmap_img_embeds"] if w == 768 else g.linear(p["gmap_img_embeds"], 768, w)
    steps = g.op("Min", [p["gmap_step_ids"], g.const(99)])  # 100 step embeddings, as ETPNav
    x = g.op("Add", [img, g.op("Gather", [g.randn((100, w), 0.02, "step"), steps])])
    x = g.op("Add", [x, g.layernorm(g.linear(p["gmap_pos_fts"], 7, w), w, 1e-12)])
    if with_landmarks:
        lm = g.input("gmap_landmark_fts", F32, ["B", "N", 512])
        x = g.op("Add", [x, g.layernorm(g.linear(lm, 512, w), w, 1e-12)])
    txt_mask = g.mask_to_additive(p["txt_masks"])
    node_mask = g.mask_to_additive(p["gmap_masks"])
    for _ in range(pc["layers"]):
        x = g.layernorm(g.op("Add", [x, g.attention(x, w, pc["heads"], txt_mask, ctx=txt)]), w, 1e-12)
        sprel = g.op("Unsqueeze", [g.op("Squeeze", [g.linear(g.op("Unsqueeze", [p["gmap_pair_dists"], g.const([3])]), 1, 1), g.const([3])]), g.const([1])])
        x = g.layernorm(g.op("Add", [x, g.attention(x, w, pc["heads"], node_mask, score_bias=sprel)]), w, 1e-12)
        x = g.layernorm(g.op("Add", [x, g.mlp(x, w, pc["ff"], g.gelu)]), w, 1e-12)
    h = g.layernorm(g.relu(g.linear(x, w, w)), w, 1e-12)
    logits = g.op("Squeeze", [g.linear(h, w, 1), g.const([2])])
    g.output(mask_logits(g, logits, p), "logits", F32, ["B", "N"])


def build_landmark_scorer(g, c):
    """FILD-Nav E_l: Linear, ReLU, LayerNorm, Dropout over [instruction; observation] -> F_S; Eq. 4."""
    w = c["lmk"]["width"]
    txt = g.input("text_features", F32, ["B", 512])
    img = g.input("image_features", F32, ["B", 512])
    lmk = g.input("landmark_features", F32, ["B", "K", 512])
    s = g.layernorm(g.relu(g.linear(g.op("Concat", [txt, img], axis=1), 1024, w)), w)
    if w != 512:
        s = g.linear(s, w, 512)
    g.output(s, "state_features", F32, ["B", 512])
    scores = g.op("MatMul", [g.l2norm(lmk), g.op("Unsqueeze", [g.l2norm(s), g.const([2])])])
    g.output(g.op("Squeeze", [scores, g.const([2])]), "scores", F32, ["B", "K"])


# -- OVL-MAP (src/agents/ovlmap/contracts.rs) -------------------------------------------------
def build_lseg_image(g, c):
    """LSeg image encoder stand-in: ViT patch tokens, a conv upsampling head, unit 512-d pixels."""
    lc = c["lseg"]
    w, p, hc = lc["width"], lc["patch"], lc["head"]
    n_side = 224 // p
    x = g.input("rgb", F32, ["N", 3, 224, 224])
    t = vit_tokens(g, x, w, p)
    for _ in range(lc["layers"]):
        t = g.pre_ln_block(t, w, lc["heads"], lc["ff"], g.gelu)
    t = g.layernorm(t, w)
    patches = g.op("Slice", [t, g.const([1]), g.const([1 << 30]), g.const([1])])  # DPT's readout "ignore"
    y = g.op("Reshape", [g.op("Transpose", [patches], perm=[0, 2, 1]), g.const([0, w, n_side, n_side])])
    y = g.relu(g.conv(y, w, hc, 3, bias=True))
    side = n_side
    while side < lc["out"]:  # x2 bilinear + conv per stage, as DPT's fusion blocks
        y = g.op("Resize", [y, "", g.fconst([1, 1, 2, 2])], mode="linear")
        y = g.relu(g.conv(y, hc, hc, 3, bias=True))
        side *= 2
    y = g.conv(y, hc, 512, 1, pad=0, bias=True)
    # LSeg normalises pixel embeddings before the dot product with CLIP text features
    g.output(g.l2norm(y, axis=1), "pixel_embeddings", F32, ["N", 512, "H", "W"])


def lstm_step(g, x, din, h, c, s):
    """One LSTM cell step (PyTorch gate order i, f, g, o) with MatMul/Sigmoid/Tanh."""
    gates = g.op("Add", [g.linear(x, din, 4 * s), g.linear(h, s, 4 * s, bias=False)])
    i, f, gg, o = g.op("Split", [gates, g.const([s] * 4)], axis=1, n_out=4)
    c2 = g.op("Add", [g.op("Mul", [g.op("Sigmoid", [f]), c]),
                      g.op("Mul", [g.op("Sigmoid", [i]), g.op("Tanh", [gg])])])
    return g.op("Mul", [g.op("Sigmoid", [o]), g.op("Tanh", [c2])]), c2


def gru_step(g, x, din, h, s):
    """One GRU cell step (PyTorch's formulation: r gates the hidden part of n)."""
    xr, xz, xn = g.op("Split", [g.linear(x, din, 3 * s), g.const([s] * 3)], axis=1, n_out=3)
    hr, hz, hn = g.op("Split", [g.linear(h, s, 3 * s), g.const([s] * 3)], axis=1, n_out=3)
    r = g.op("Sigmoid", [g.op("Add", [xr, hr])])
    z = g.op("Sigmoid", [g.op("Add", [xz, hz])])
    n = g.op("Tanh", [g.op("Add", [xn, g.op("Mul", [r, hn])])])
    one_minus_z = g.op("Sub", [g.fconst(1.0), z])
    return g.op("Add", [g.op("Mul", [one_minus_z, n]), g.op("Mul", [z, h])])


def masked_mean(g, x, mask_f):
    """(B,L,D), (B,L) float 1/0 -> (B,D) mean over the kept rows (zero when none is kept)."""
    m = g.op("Unsqueeze", [mask_f, g.const([2])])
    s = g.op("ReduceSum", [g.op("Mul", [x, m]), g.const([1])], keepdims=0)
    n = g.op("ReduceSum", [m, g.const([1])], keepdims=0)
    return g.op("Div", [s, g.op("Max", [n, g.fconst(1.0)])])


def polar_features(g, pg):
    """(B,2) (distance, angle) -> (B,3) (distance, cos, sin), as habitat embeds a point goal."""
    rho = g.op("Slice", [pg, g.const([0]), g.const([1]), g.const([1])])
    phi = g.op("Slice", [pg, g.const([1]), g.const([2]), g.const([1])])
    return g.op("Concat", [rho, g.op("Cos", [phi]), g.op("Sin", [phi])], axis=1)


def recurrent_inputs(g, names=("h", "c")):
    return [g.input(n, F32, ["B", "S"]) for n in names]


def build_ovl_waypoint(g, c, variant="default"):
    """Sec. III-C: instruction attention (map tokens Q, text K/V), region pooling, Eq. 6-7."""
    oc = c["ovl"]
    w, s, pw = oc["width"], oc["state"], oc["proj"]
    if variant != "rgbd":
        mf = g.input("map_features", F32, ["B", "G", "G", 512])
        mm = g.input("map_mask", I64, ["B", "G", "G"])
    txt = g.input("txt_embeds", F32, ["B", "T", 768])
    tm = g.input("txt_masks", I64, ["B", "T"])
    rgb = g.input("rgb_features", F32, ["B", 512])
    dep = g.input("depth_features", F32, ["B", 128, 4, 4])
    h, cc = recurrent_inputs(g)
    parts, din = [], 0
    if variant != "rgbd":
        tok = g.linear(g.op("Reshape", [mf, g.const([0, -1, 512])]), 512, w)  # (B, G*G, w)
        m = g.op("Cast", [g.op("Reshape", [mm, g.const([0, -1])])], to=F32)
        if variant == "default":
            # one cross-modal Transformer layer: M~ = LN(M + Attn(Q=M, K=V=I)), LN(M~ + FFN)
            a = g.attention(tok, w, oc["heads"], g.mask_to_additive(tm), ctx=txt, dctx=768)
            t = g.layernorm(g.op("Add", [tok, a]), w)
            t = g.layernorm(g.op("Add", [t, g.mlp(t, w, oc["ff"], g.gelu)]), w)
            # region pooling as attention pooling over observed cells (unobserved ones get -1e4)
            sc = g.op("Squeeze", [g.linear(t, w, 1), g.const([2])])
            sc = g.op("Add", [sc, g.op("Mul", [g.op("Sub", [g.fconst(1.0), m]), g.fconst(-10000.0)])])
            p = g.op("Unsqueeze", [g.op("Softmax", [sc], axis=-1), g.const([1])])
            parts.append(g.op("Squeeze", [g.op("MatMul", [p, t]), g.const([1])]))
        else:  # Table III row 2: the map without instruction attention, mean over observed cells
            parts.append(masked_mean(g, tok, m))
        din += w
    if variant != "default":
        # without attention the instruction enters as its masked mean (Fig. 3(b): RGB-D + instruction)
        tmean = masked_mean(g, txt, g.op("Cast", [tm], to=F32))
        parts.append(g.relu(g.linear(tmean, 768, w)))
        din += w
    parts.append(g.relu(g.linear(rgb, 512, pw)))  # f_r
    parts.append(g.relu(g.linear(g.op("Flatten", [dep], axis=1), 2048, pw)))  # f_d
    din += 2 * pw
    h2, c2 = lstm_step(g, g.op("Concat", parts, axis=1), din, h, cc, s)  # Eq. 6
    g.output(g.linear(h2, s, 2), "waypoint", F32, ["B", 2])  # Eq. 7: y_t^a = W_a h_t^h + b_a
    g.output(g.linear(h2, s, 1), "stop_logit", F32, ["B", 1])
    g.output(h2, "h_out", F32, ["B", "S"])
    g.output(c2, "c_out", F32, ["B", "S"])
    g.meta = {"vln.state_size": s}


def build_pointgoal_policy(g, c):
    """DD-PPO's policy shape (habitat PointNavBaselineNet): depth CNN + goal + previous action, GRU."""
    pc = c["ppo"]
    c1, c2, c3 = pc["ch"]
    s, e = pc["state"], pc["emb"]
    d = g.input("depth", F32, ["B", 256, 256, 1])
    pg = g.input("pointgoal", F32, ["B", 2])
    pa = g.input("prev_action", I64, ["B"])
    (h,) = recurrent_inputs(g, ("rnn_state",))
    x = g.op("AveragePool", [g.op("Transpose", [d], perm=[0, 3, 1, 2])], kernel_shape=[2, 2], strides=[2, 2])
    x = g.relu(g.conv(x, 1, c1, 8, 4, pad=0, bias=True))  # habitat SimpleCNN: 8/4, 4/2, 3/1
    x = g.relu(g.conv(x, c1, c2, 4, 2, pad=0, bias=True))
    x = g.relu(g.conv(x, c2, c3, 3, 1, pad=0, bias=True))  # 128 -> 31 -> 14 -> 12
    vis = g.relu(g.linear(g.op("Flatten", [x], axis=1), c3 * 12 * 12, pc["feat"]))
    goal = g.linear(polar_features(g, pg), 3, e)
    act = g.op("Gather", [g.randn((5, e), 0.1, "act"), pa])  # 0 = start, 1 + action index
    din = pc["feat"] + 2 * e
    h2 = gru_step(g, g.op("Concat", [vis, goal, act], axis=1), din, h, s)
    g.output(g.linear(h2, s, 4), "logits", F32, ["B", 4])  # Eq. 8 before the softmax
    g.output(h2, "rnn_state_out", F32, ["B", "S"])
    g.meta = {"vln.state_size": s}


def build_ovl_velocity(g, c):
    """Eq. 10-11: LSTM over [f_r, f_d, a_t^h], sigmoid head over [h_t^l, a_{t-1}^l]."""
    vc = c["vel"]
    s, pw, e = vc["state"], vc["proj"], vc["emb"]
    rgb = g.input("rgb_features", F32, ["B", 512])
    dep = g.input("depth_features", F32, ["B", 128, 4, 4])
    sg = g.input("subgoal", F32, ["B", 2])
    pv = g.input("prev_velocity", F32, ["B", 2])
    h, cc = recurrent_inputs(g)
    fr = g.relu(g.linear(rgb, 512, pw))
    fd = g.relu(g.linear(g.op("Flatten", [dep], axis=1), 2048, pw))
    ah = g.relu(g.linear(polar_features(g, sg), 3, e))
    h2, c2 = lstm_step(g, g.op("Concat", [fr, fd, ah], axis=1), 2 * pw + e, h, cc, s)  # Eq. 10
    y = g.op("Sigmoid", [g.linear(g.op("Concat", [h2, pv], axis=1), s + 2, 3)])  # Eq. 11
    g.output(g.op("Slice", [y, g.const([0]), g.const([2]), g.const([1])]), "velocity", F32, ["B", 2])
    g.output(g.op("Slice", [y, g.const([2]), g.const([3]), g.const([1])]), "stop_prob", F32, ["B", 1])
    g.output(h2, "h_out", F32, ["B", "S"])
    g.output(c2, "c_out", F32, ["B", "S"])
    g.meta = {"vln.state_size": s}


# ---------------------------------------------------------------------------------------------
# Synthetic stand-ins (no training; see docs/models.md for what each computes)
# ---------------------------------------------------------------------------------------------
PAL = V.palette()
P = len(PAL)
PAL_IDX = {name: i for i, (name, _) in enumerate(PAL)}
SIGMA2 = 0.01  # palette softness (RGB units squared): sigma 0.1


def concept_basis(dim, seed):
    """P orthonormal directions (rows), one per palette concept, shared by image and text towers."""
    q, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((dim, P)))
    return q.T.astype(np.float32)


E512 = concept_basis(512, 1234)
E768 = concept_basis(768, 5678)


def unnormalise(g, x, mean, std):
    return g.op("Add", [g.op("Mul", [x, g.fconst(std.reshape(1, 3, 1, 1))]), g.fconst(mean.reshape(1, 3, 1, 1))])


def palette_membership(g, rgb01, pool):
    """(N,3,224,224) in [0,1] -> (N, HW, P) soft assignment of each pooled pixel to the palette."""
    x = g.op("AveragePool", [rgb01], kernel_shape=[pool, pool], strides=[pool, pool])
    x = g.op("Transpose", [g.op("Reshape", [x, g.const([0, 3, -1])])], perm=[0, 2, 1])
    cols = np.array([c for _, c in PAL], np.float32)  # (P,3)
    logits = g.op("Add", [g.op("MatMul", [x, g.fconst(cols.T * 2.0 / SIGMA2)]),
                          g.fconst(-np.sum(cols ** 2, 1) / SIGMA2)])
    return g.op("Softmax", [logits], axis=-1)


def syn_image_tower(g, mean, std, basis, name, dim):
    x = g.input("rgb", F32, ["N", 3, 224, 224])
    m = palette_membership(g, unnormalise(g, x, mean, std), 4)
    hist = g.op("ReduceMean", [m, g.const([1])], keepdims=0)  # (N,P) share of the view per concept
    g.output(g.l2norm(g.linear_w(hist, basis)), name, F32, ["N", dim])


def token_table(tok_json, dim_basis):
    strings = V.token_strings(tok_json)
    concepts = V.word_concepts()
    n = max(strings) + 1
    t = np.zeros((n, dim_basis.shape[1]), np.float32)
    for i, s in strings.items():
        for cname, wgt in concepts.get(s, {}).items():
            t[i] += wgt * dim_basis[PAL_IDX[cname]]
    return t, strings


def syn_clip_text(g, tok_json):
    ids = g.input("input_ids", I64, ["N", 77])
    table, strings = token_table(tok_json, E512)
    emb = g.op("ReduceSum", [g.op("Gather", [g.init(table, "tab", param=False), ids]), g.const([1])], keepdims=0)
    inv = {}
    for i, s in strings.items():
        inv.setdefault(s, i)
    a_ids = g.op("Slice", [ids, g.const([0]), g.const([-1]), g.const([1])])
    b_ids = g.op("Slice", [ids, g.const([1]), g.const([1 << 30]), g.const([1])])
    for (a, b), cls in V.BIGRAMS.items():
        ia, ib = tok_json["model"]["vocab"][a + "</w>"], tok_json["model"]["vocab"][b + "</w>"]
        hit = g.op("And", [g.op("Equal", [a_ids, g.const(ia)]), g.op("Equal", [b_ids, g.const(ib)])])
        cnt = g.op("ReduceSum", [g.op("Cast", [hit], to=F32), g.const([1])], keepdims=1)
        fix = E512[PAL_IDX[cls]] - table[ia] - table[ib]
        emb = g.op("Add", [emb, g.op("Mul", [cnt, g.fconst(fix[None, :])])])
    g.output(g.l2norm(emb), "text_features", F32, ["N", 512])


def syn_text_encoder(g, tok_json):
    ids = g.input("input_ids", I64, ["B", "T"])
    mask = g.input("attention_mask", I64, ["B", "T"])
    table, _ = token_table(tok_json, E512)
    table = np.concatenate([table, np.zeros((table.shape[0], 256), np.float32)], 1)
    T = g.op("Squeeze", [g.dim(ids, 1), g.const([0])])
    pos = np.zeros((512, 768), np.float32)
    k = np.arange(128)
    ang = np.arange(512)[:, None] / (10000 ** (k[None, :] / 128))
    pos[:, 512:640], pos[:, 640:768] = np.sin(ang), np.cos(ang)
    e = g.op("Add", [g.op("Gather", [g.init(table, "tab", param=False), ids]),
                     g.op("Gather", [g.init(pos, "pos", param=False), g.op("Range", [g.const(0), T, g.const(1)])])])
    m = g.op("Unsqueeze", [g.op("Cast", [mask], to=F32), g.const([2])])
    g.output(g.op("Mul", [e, m]), "text_embeds", F32, ["B", "T", 768])


DEPTH_THRESH = ((np.arange(128) + 0.5) / 128).astype(np.float32)  # normalised depth (x 10 m)


def syn_depth_encoder(g):
    d = g.input("depth", F32, ["N", 256, 256, 1])
    x = g.op("AveragePool", [g.op("Transpose", [d], perm=[0, 3, 1, 2])], kernel_shape=[8, 8], strides=[8, 8])
    x = g.op("Sigmoid", [g.op("Mul", [g.op("Sub", [x, g.fconst(DEPTH_THRESH.reshape(1, 128, 1, 1))]), g.fconst(50.0)])])
    x = g.op("AveragePool", [x], kernel_shape=[8, 8], strides=[8, 8])  # share of each cell beyond t_c
    g.output(x, "depth_features", F32, ["N", 128, 4, 4])


def syn_free_space(g, d):
    """(B,12,128,4,4) synthetic depth features -> (B,12,10,12) logits over (angle, distance)."""
    dist = 0.25 * (np.arange(12) + 1)
    ch = np.clip(np.round((dist + 0.5) / 10.0 * 128 - 0.5), 0, 127).astype(np.int64)
    f = g.op("Gather", [d, g.const(ch)], axis=2)  # (B,12,12,4,4): free beyond d_j + 0.5 m
    f = g.op("ReduceMean", [g.op("Slice", [f, g.const([1]), g.const([3]), g.const([3])]), g.const([3])], keepdims=0)
    ang = -15.0 + 3.0 * (np.arange(10) + 0.5)  # degrees right of the view's centre
    w2 = np.clip((ang + 11.25) / 22.5, 0, 1)
    cols = np.zeros((4, 10), np.float32)
    cols[1], cols[2] = 1 - w2, w2
    f = g.op("Transpose", [g.linear_w(f, cols)], perm=[0, 1, 3, 2])  # (B,12,10,12)
    return g.op("Add", [g.op("Mul", [f, g.fconst(6.0)]), g.fconst(0.3 * np.arange(12))])


def syn_waypoint_predictor(g):
    d = g.input("depth_features", F32, ["B", 12, 128, 4, 4])
    g.output(g.op("Reshape", [syn_free_space(g, d), g.const([0, 120, 12])]), "logits", F32, ["B", 120, 12])


def syn_fild_waypoint_predictor(g, with_landmarks=True):
    g.input("rgb", F32, ["B", 12, 768])
    d = g.input("depth_features", F32, ["B", 12, 128, 4, 4])
    f = syn_free_space(g, d)
    if with_landmarks:
        lm = g.input("landmark", F32, ["B", 12, 512])
        n = g.op("ReduceL2", [lm, g.const([2])], keepdims=1)  # (B,12,1)
        f = g.op("Add", [f, g.op("Mul", [g.op("Unsqueeze", [n, g.const([3])]), g.fconst(4.0)])])
    g.output(g.op("Reshape", [f, g.const([0, 120, 12])]), "logits", F32, ["B", 120, 12])


def place(rows, at):
    """Fixed (rows x 768) matrix that copies a rows-wide feature into columns at..at+rows."""
    m = np.zeros((rows, 768), np.float32)
    m[np.arange(rows), at + np.arange(rows)] = 1.0
    return m


SEM_MAP = np.zeros((64, P, 1, 1), np.float32)
SEM_MAP[np.arange(P), np.arange(P), 0, 0] = 1.0


def syn_semantic_encoder(g):
    x = g.input("rgb", F32, ["N", 3, 224, 224])
    m = palette_membership(g, unnormalise(g, x, IMNET_MEAN, IMNET_STD), 4)  # (N,3136,P)
    m = g.op("Reshape", [g.op("Transpose", [m], perm=[0, 2, 1]), g.const([0, P, 56, 56])])
    m = g.op("AveragePool", [m], kernel_shape=[4, 4], strides=[4, 4])
    g.output(g.op("Conv", [m, g.fconst(SEM_MAP)], kernel_shape=[1, 1]), "semantic_features", F32, ["N", 64, 14, 14])


def syn_pano_extras(g, like_mask_src):
    ang = g.input("angle", F32, ["B", "L", 4])
    nav = g.input("nav_types", I64, ["B", "L"])
    lengths = g.input("lengths", I64, ["B"])
    onehot = g.op("Cast", [g.op("Equal", [g.op("Unsqueeze", [nav, g.const([2])]), g.const([0, 1, 2])])], to=F32)
    e = g.op("Add", [g.linear_w(ang, place(4, 704)), g.linear_w(onehot, place(3, 708))])
    m = g.op("Unsqueeze", [g.op("Cast", [g.seq_mask_from_lengths(lengths, like_mask_src)], to=F32), g.const([2])])
    return e, m


def syn_panorama_encoder(g):
    rgb = g.input("rgb", F32, ["B", "L", 512])
    dep = g.input("depth", F32, ["B", "L", 128])
    e, m = syn_pano_extras(g, rgb)
    x = g.op("Add", [g.op("Add", [g.linear_w(rgb, place(512, 0)), g.linear_w(dep, place(128, 512))]), e])
    g.output(g.op("Mul", [x, m]), "pano_embeds", F32, ["B", "L", 768])


def syn_mvtopo_panorama_encoder(g):
    vis = g.input("visual", F32, ["B", "L", 768])
    e, m = syn_pano_extras(g, vis)
    g.output(g.op("Mul", [g.op("Add", [vis, e]), m]), "pano_embeds", F32, ["B", "L", 768])


def syn_mvtopo_fusion(g, fusion="late", pool="max"):
    rgb = g.input("rgb", F32, ["N", 512])
    d = g.input("depth", F32, ["N", 128, 4, 4])
    dap = g.op("Flatten", [g.op("GlobalAveragePool", [d])], axis=1)
    v = g.op("Add", [g.linear_w(rgb, place(512, 0)), g.linear_w(dap, place(128, 512))])
    if fusion != "none":
        s = g.input("semantic", F32, ["N", 64, 14, 14])
        sp = g.op("Flatten", [g.op("GlobalMaxPool" if pool == "max" else "GlobalAveragePool", [s])], axis=1)
        v = g.op("Add", [v, g.linear_w(sp, place(64, 640))])
    g.output(v, "visual", F32, ["N", 768])


def syn_planner(g, with_landmarks=False):
    p = planner_inputs(g)
    sl = lambda x, a, b: g.op("Slice", [x, g.const([a]), g.const([b]), g.const([-1])])  # noqa: E731
    m = g.op("Unsqueeze", [g.op("Cast", [p["txt_masks"]], to=F32), g.const([2])])
    txt = g.l2norm(g.op("ReduceSum", [g.op("Mul", [sl(p["txt_embeds"], 0, 512), m]), g.const([1])], keepdims=0))
    node = g.l2norm(sl(p["gmap_img_embeds"], 0, 512))
    cos = g.op("Squeeze", [g.op("MatMul", [node, g.op("Unsqueeze", [txt, g.const([2])])]), g.const([2])])
    path = g.op("Squeeze", [sl(p["gmap_pos_fts"], 3, 4), g.const([2])])
    logits = g.op("Sub", [g.op("Mul", [cos, g.fconst(10.0)]), g.op("Mul", [path, g.fconst(2.0)])])
    if with_landmarks:
        lm = g.input("gmap_landmark_fts", F32, ["B", "N", 512])
        logits = g.op("Add", [logits, g.op("Mul", [g.op("ReduceL2", [lm, g.const([2])], keepdims=0), g.fconst(5.0)])])
    N = g.op("Squeeze", [g.dim(p["gmap_img_embeds"], 1), g.const([0])])
    is_stop = g.op("Cast", [g.op("Equal", [g.op("Range", [g.const(0), N, g.const(1)]), g.const(0)])], to=F32)
    logits = g.op("Add", [logits, g.op("Mul", [is_stop, g.fconst(3.0)])])  # constant stop logit
    g.output(mask_logits(g, logits, p), "logits", F32, ["B", "N"])


def syn_landmark_scorer(g):
    g.input("text_features", F32, ["B", 512])
    img = g.input("image_features", F32, ["B", 512])
    lmk = g.input("landmark_features", F32, ["B", "K", 512])
    s = g.l2norm(img)
    g.output(s, "state_features", F32, ["B", 512])
    scores = g.op("MatMul", [g.l2norm(lmk), g.op("Unsqueeze", [s, g.const([2])])])
    g.output(g.op("Squeeze", [scores, g.const([2])]), "scores", F32, ["B", "K"])


# -- OVL-MAP stand-ins -------------------------------------------------------------------------
LSEG_MEAN = np.full(3, 0.5, np.float32)
LSEG_STD = np.full(3, 0.5, np.float32)
LSEG_SYN_SIDE = 56  # 224 / 4: the palette pooling of clip_image, kept per pixel


def syn_lseg_image(g):
    x = g.input("rgb", F32, ["N", 3, 224, 224])
    m = palette_membership(g, unnormalise(g, x, LSEG_MEAN, LSEG_STD), 4)  # (N,3136,P)
    # each pixel's concept mix in clip_text's concept space, unit length like LSeg's embeddings
    e = g.l2norm(g.linear_w(m, E512))
    e = g.op("Reshape", [g.op("Transpose", [e], perm=[0, 2, 1]), g.const([0, 512, LSEG_SYN_SIDE, LSEG_SYN_SIDE])])
    g.output(e, "pixel_embeddings", F32, ["N", 512, "H", "W"])


def cut(g, x, a, b, axis=-1):
    return g.op("Slice", [x, g.const([a]), g.const([b]), g.const([axis])])


SYN_WP = dict(reach=2.0, match=0.1, ahead=0.25, stop_near=0.5, stop_view=0.6, stop_gain=10.0, min_steps=2)


def syn_instruction(g, txt, tm):
    """Unit (B,512): the masked sum of the text's dims 0..511 (the concept directions of its words)."""
    m = g.op("Unsqueeze", [g.op("Cast", [tm], to=F32), g.const([2])])
    return g.l2norm(g.op("ReduceSum", [g.op("Mul", [cut(g, txt, 0, 512), m]), g.const([1])], keepdims=0))


def syn_cos(g, x, unit_txt):
    """(B,L,512) x (B,512) -> (B,L) cosine (zero rows give 0)."""
    return g.op("Squeeze", [g.op("MatMul", [g.l2norm(x), g.op("Unsqueeze", [unit_txt, g.const([2])])]), g.const([2])])


def syn_free_space_waypoint(g, dep):
    """(forward, left) from the synthetic depth features: forward up to 2 m short of 0.5 m before an
    obstacle in the middle columns, sideways toward the freer outer column, a left turn when boxed in."""
    # sum over the 128 thresholds of "share beyond t_c" ~ 128 x normalised depth, so x 10/128 = metres
    band = cut(g, dep, 1, 3, axis=2)  # the horizon rows
    dm = g.op("Mul", [g.op("ReduceMean", [g.op("ReduceSum", [band, g.const([1])], keepdims=0), g.const([1])], keepdims=0),
                      g.fconst(10.0 / 128)])  # (B,4) metres per column, column 0 = image left
    centre = g.op("ReduceMean", [cut(g, dm, 1, 3), g.const([1])], keepdims=1)
    fwd = g.op("Clip", [g.op("Sub", [centre, g.fconst(0.5)]), g.fconst(0.0), g.fconst(SYN_WP["reach"])])
    left = g.op("Clip", [g.op("Mul", [g.op("Sub", [cut(g, dm, 0, 1), cut(g, dm, 3, 4)]), g.fconst(0.5)]),
                         g.fconst(-1.0), g.fconst(1.0)])
    # boxed in (nothing ahead, no side freer): 1 m to the left, so the agent turns and looks again
    blocked = g.op("Mul", [g.op("Relu", [g.op("Sub", [g.fconst(1.0), g.op("Mul", [fwd, g.fconst(4.0)])])]),
                           g.op("Relu", [g.op("Sub", [g.fconst(1.0), g.op("Mul", [g.op("Abs", [left]), g.fconst(4.0)])])])])
    return g.op("Concat", [fwd, g.op("Add", [left, blocked])], axis=1)


def syn_stop_gate(g, h):
    """-10 x relu(min_steps - steps): no stop in the first calls; steps = h[:,0], counted here."""
    steps = cut(g, h, 0, 1)
    return g.op("Mul", [g.op("Relu", [g.op("Sub", [g.fconst(float(SYN_WP["min_steps"])), steps])]),
                        g.fconst(-SYN_WP["stop_gain"])])


def syn_ovl_waypoint(g, variant="default"):
    k = SYN_WP
    if variant != "rgbd":
        mf = g.input("map_features", F32, ["B", "G", "G", 512])
        mm = g.input("map_mask", I64, ["B", "G", "G"])
    txt = syn_instruction(g, g.input("txt_embeds", F32, ["B", "T", 768]), g.input("txt_masks", I64, ["B", "T"]))
    rgb = g.input("rgb_features", F32, ["B", 512])
    dep = g.input("depth_features", F32, ["B", 128, 4, 4])
    h, c = recurrent_inputs(g)
    free_wp = syn_free_space_waypoint(g, dep)
    view = syn_cos(g, g.op("Unsqueeze", [rgb, g.const([1])]), txt)  # (B,1) the forward view vs the words
    gate = syn_stop_gate(g, h)
    gain = g.fconst(k["stop_gain"])
    if variant == "rgbd":
        wp, stop = free_wp, g.op("Mul", [g.op("Sub", [view, g.fconst(k["stop_view"])]), gain])
    else:
        tok = g.op("Reshape", [mf, g.const([0, -1, 512])])
        m = g.op("Cast", [g.op("Reshape", [mm, g.const([0, -1])])], to=F32)
        if variant == "no-attention":
            # the pooled map has no direction: free space, and stop on the view or the pooled map
            pooled = g.op("Unsqueeze", [masked_mean(g, tok, m), g.const([1])])
            best = g.op("Max", [view, syn_cos(g, pooled, txt)])
            wp, stop = free_wp, g.op("Mul", [g.op("Sub", [best, g.fconst(k["stop_view"])]), gain])
        else:
            cos = g.op("Mul", [syn_cos(g, tok, txt), m])  # (B, G*G), 0 at unobserved cells
            # cell centres in cell units, (forward, left): row 0 ahead, column 0 left, agent at the centre
            G = g.op("Squeeze", [g.dim(mf, 1), g.const([0])])
            r = g.op("Cast", [g.op("Range", [g.const(0), G, g.const(1)])], to=F32)
            half = g.op("Mul", [g.op("Sub", [g.op("Cast", [G], to=F32), g.fconst(1.0)]), g.fconst(0.5)])
            off = g.op("Sub", [half, r])  # (G,)
            gg = g.op("Concat", [g.dim(mf, 1), g.dim(mf, 1)], axis=0)
            fgrid = g.op("Expand", [g.op("Unsqueeze", [off, g.const([1])]), gg])
            lgrid = g.op("Expand", [g.op("Unsqueeze", [off, g.const([0])]), gg])
            pos = g.op("Reshape", [g.op("Concat", [g.op("Unsqueeze", [fgrid, g.const([2])]),
                                                   g.op("Unsqueeze", [lgrid, g.const([2])])], axis=2), g.const([-1, 2])])
            # waypoint: 2 m toward the match-weighted centroid of the cells that show the named concepts
            s = g.op("Relu", [g.op("Sub", [cos, g.fconst(k["match"])])])
            tot = g.op("ReduceSum", [s, g.const([1])], keepdims=1)
            cen = g.op("Div", [g.op("MatMul", [s, pos]), g.op("Max", [tot, g.fconst(1e-6)])])
            d = g.op("Add", [cen, g.fconst([k["ahead"], 0.0])])  # ties (centroid on the agent) go ahead
            to_match = g.op("Mul", [g.op("Div", [d, g.op("Max", [g.op("ReduceL2", [d, g.const([1])], keepdims=1),
                                                                g.fconst(1e-6)])]), g.fconst(k["reach"])])
            wp = g.op("Where", [g.op("Greater", [tot, g.fconst(1e-3)]), to_match, free_wp])  # nothing seen: free space
            # stop: a cell within one cell of the agent shows the named concepts
            near = g.op("Cast", [g.op("LessOrEqual", [g.op("ReduceMax", [g.op("Abs", [pos]), g.const([1])], keepdims=0),
                                                      g.fconst(1.0)])], to=F32)
            best = g.op("ReduceMax", [g.op("Mul", [cos, near]), g.const([1])], keepdims=1)
            stop = g.op("Mul", [g.op("Sub", [best, g.fconst(k["stop_near"])]), gain])
    g.output(wp, "waypoint", F32, ["B", 2])
    g.output(g.op("Add", [stop, gate]), "stop_logit", F32, ["B", 1])
    g.output(g.op("Add", [h, g.fconst([1.0])]), "h_out", F32, ["B", "S"])  # S = 1: the step count
    g.output(g.op("Identity", [c]), "c_out", F32, ["B", "S"])
    g.meta = {"vln.state_size": 1, **{f"vln.syn.{a}": b for a, b in k.items()}}


SYN_PG = dict(stop_distance=0.25, turn_angle_deg=7.5, logit=10.0)


def syn_pointgoal_policy(g):
    g.input("depth", F32, ["B", 256, 256, 1])
    pg = g.input("pointgoal", F32, ["B", 2])
    g.input("prev_action", I64, ["B"])
    (h,) = recurrent_inputs(g, ("rnn_state",))
    rho, phi = cut(g, pg, 0, 1), cut(g, pg, 1, 2)
    t = float(np.deg2rad(SYN_PG["turn_angle_deg"]))
    f = lambda b: g.op("Cast", [b], to=F32)  # noqa: E731
    stop = f(g.op("Less", [rho, g.fconst(SYN_PG["stop_distance"])]))
    left = f(g.op("Greater", [phi, g.fconst(t)]))  # counter-clockwise positive
    right = f(g.op("Less", [phi, g.fconst(-t)]))
    go = g.op("Sub", [g.fconst(1.0), stop])
    ahead = g.op("Mul", [go, g.op("Sub", [g.op("Sub", [g.fconst(1.0), left]), right])])
    onehot = g.op("Concat", [stop, ahead, g.op("Mul", [go, left]), g.op("Mul", [go, right])], axis=1)
    g.output(g.op("Mul", [onehot, g.fconst(SYN_PG["logit"])]), "logits", F32, ["B", 4])
    g.output(g.op("Identity", [h]), "rnn_state_out", F32, ["B", "S"])
    g.meta = {"vln.state_size": 1, **{f"vln.syn.{a}": b for a, b in SYN_PG.items()}}


SYN_VEL = dict(k_ang=4.0, k_lin_dist=8.0, lin_dist=0.3, k_lin_ang=10.0, lin_ang=0.35, k_stop=20.0, stop_distance=0.3)


def syn_ovl_velocity(g):
    k = SYN_VEL
    g.input("rgb_features", F32, ["B", 512])
    g.input("depth_features", F32, ["B", 128, 4, 4])
    sg = g.input("subgoal", F32, ["B", 2])
    g.input("prev_velocity", F32, ["B", 2])
    h, c = recurrent_inputs(g)
    rho, phi = cut(g, sg, 0, 1), cut(g, sg, 1, 2)
    sig = lambda a, x: g.op("Sigmoid", [g.op("Mul", [x, g.fconst(a)])])  # noqa: E731
    ang = sig(k["k_ang"], phi)  # 0.5 = no turn, above = counter-clockwise (left)
    lin = g.op("Mul", [sig(k["k_lin_dist"], g.op("Sub", [rho, g.fconst(k["lin_dist"])])),
                       sig(k["k_lin_ang"], g.op("Sub", [g.fconst(k["lin_ang"]), g.op("Abs", [phi])]))])
    g.output(g.op("Concat", [lin, ang], axis=1), "velocity", F32, ["B", 2])
    g.output(sig(k["k_stop"], g.op("Sub", [g.fconst(k["stop_distance"]), rho])), "stop_prob", F32, ["B", 1])
    g.output(g.op("Identity", [h]), "h_out", F32, ["B", "S"])
    g.output(g.op("Identity", [c]), "c_out", F32, ["B", "S"])
    g.meta = {"vln.state_size": 1, **{f"vln.syn.{a}": b for a, b in k.items()}}


# ---------------------------------------------------------------------------------------------
# monoVLN (seed 004): MobileSAM image encoder, BEV waypoint predictor, IPC view encoder
# ---------------------------------------------------------------------------------------------
def build_mobilesam_image(g, c):
    """Conv stand-in of MobileSAM's image encoder: stride 4, 2, 2 stages to the 64 x 64 grid, the
    SAM neck (1x1 conv to 256, 3x3 conv), no attention."""
    sc = c["sam"]
    x = g.input("rgb", F32, ["N", 3, 1024, 1024])
    a, b, d = sc["ch"]
    y = g.relu(g.conv(x, 3, a, 4, stride=4, pad=0, bias=True))  # 256 x 256
    y = g.relu(g.conv(y, a, b, 3, stride=2, bias=True))  # 128 x 128
    y = g.relu(g.conv(y, b, d, 3, stride=2, bias=True))  # 64 x 64
    for _ in range(sc["blocks"]):
        y = g.op("Add", [y, g.relu(g.conv(y, d, d, 3, bias=True))])
    y = g.conv(y, d, sc["neck"], 1, pad=0)
    y = g.conv(y, sc["neck"], 256, 3) if sc["neck"] == 256 else g.conv(y, sc["neck"], 256, 1, pad=0)
    g.output(y, "image_embeddings", F32, ["N", 256, 64, 64])


def unet(g, x, w, out_ch):
    """Two-level U-Net on 192 x 192: down 96, 48; up with skip concatenation."""
    e1 = g.relu(g.conv(x, w, w, 3, bias=True))
    e2 = g.relu(g.conv(e1, w, 2 * w, 3, stride=2, bias=True))  # 96
    e3 = g.relu(g.conv(e2, 2 * w, 2 * w, 3, stride=2, bias=True))  # 48
    u2 = g.op("Resize", [e3, "", g.fconst([1, 1, 2, 2])], mode="nearest")
    d2 = g.relu(g.conv(g.op("Concat", [u2, e2], axis=1), 4 * w, 2 * w, 3, bias=True))
    u1 = g.op("Resize", [d2, "", g.fconst([1, 1, 2, 2])], mode="nearest")
    return g.conv(g.op("Concat", [u1, e1], axis=1), 3 * w, out_ch, 3, bias=True)


def build_mono_bev_waypoint(g, c):
    """Sec. 3.4: a first U-Net completes the BEV features, a second predicts the heatmap."""
    w = c["bev"]["width"]
    x = g.input("bev_features", F32, ["B", 256, 192, 192])
    y = g.relu(g.conv(x, 256, w, 1, pad=0, bias=True))
    y = g.relu(unet(g, y, w, w))  # completion
    h = unet(g, y, w, 1)  # heatmap
    g.output(g.op("Squeeze", [h, g.const([1])]), "heatmap", F32, ["B", 192, 192])


def build_mono_view_encoder(g, c):
    """Sec. 3.5: ViT tokens of 4 x 4 patches of the rendered map, masked tokens set to zero, a
    [CLS] token, pre-LN blocks; the [CLS] token through a Linear to CLIP's 512."""
    mc = c["mae"]
    w = mc["width"]
    x = g.input("feature_map", F32, ["N", 256, 32, 32])
    m = g.input("token_mask", F32, ["N", 64])
    t = g.conv(x, 256, w, 4, stride=4, pad=0, gain=1.0)
    t = g.op("Transpose", [g.op("Reshape", [t, g.const([0, w, -1])])], perm=[0, 2, 1])  # (N,64,w)
    keep = g.op("Unsqueeze", [g.op("Sub", [g.fconst(np.ones(1, np.float32)), m]), g.const([2])])
    t = g.op("Add", [g.op("Mul", [t, keep]), g.randn((1, 64, w), 0.02, "pos")])
    cls = g.randn((1, 1, w), 0.02, "cls")
    shape = g.op("Concat", [g.batch_dim(x), g.const([1, w])], axis=0)
    t = g.op("Concat", [g.op("Expand", [cls, shape]), t], axis=1)
    for _ in range(mc["layers"]):
        t = g.pre_ln_block(t, w, mc["heads"], mc["ff"], g.gelu)
    tok = g.op("Squeeze", [g.op("Slice", [g.layernorm(t, w), g.const([0]), g.const([1]), g.const([1])]), g.const([1])])
    g.output(g.linear(tok, w, 512), "view_features", F32, ["N", 512])


SYN_MONO = dict(ring=2.0, ring_width=0.75, obs_gain=6.0, ring_gain=3.0)


def syn_mobilesam_image(g):
    """Each 16 x 16 block's palette membership (as clip_image's, per cell), in channels 0..P-1."""
    x = g.input("rgb", F32, ["N", 3, 1024, 1024])
    m = palette_membership(g, unnormalise(g, x, IMNET_MEAN, IMNET_STD), 16)  # (N,4096,P)
    m = g.op("Reshape", [g.op("Transpose", [m], perm=[0, 2, 1]), g.const([0, P, 64, 64])])
    g.output(g.op("Conv", [m, g.fconst(SEM_MAP_256)], kernel_shape=[1, 1]), "image_embeddings", F32, ["N", 256, 64, 64])


SEM_MAP_256 = np.zeros((256, P, 1, 1), np.float32)
SEM_MAP_256[np.arange(P), np.arange(P), 0, 0] = 1.0


def syn_mono_bev_waypoint(g):
    """Observed cells (the features' sum is the rendered opacity), smoothed over 0.45 m, on a
    ring prior around `ring` metres: waypoints go to observed ground about 2 m away. It cannot
    tell floor from furniture tops: nothing here knows heights."""
    k = SYN_MONO
    x = g.input("bev_features", F32, ["B", 256, 192, 192])
    obs = g.op("ReduceSum", [x, g.const([1])], keepdims=1)  # (B,1,192,192)
    obs = g.op("AveragePool", [obs], kernel_shape=[9, 9], strides=[1, 1], pads=[4, 4, 4, 4], count_include_pad=1)
    r = np.hypot(np.arange(192) + 0.5 - 96, (np.arange(192) + 0.5 - 96)[:, None]) * 0.05
    prior = (-((r - k["ring"]) / k["ring_width"]) ** 2).astype(np.float32)[None, None]
    h = g.op("Add", [g.op("Mul", [obs, g.fconst(k["obs_gain"])]), g.fconst(prior * k["ring_gain"])])
    g.output(g.op("Squeeze", [h, g.const([1])]), "heatmap", F32, ["B", 192, 192])


def syn_mono_view_encoder(g):
    """clip_image's formula over the rendered map: the concept shares of the unmasked tokens'
    channels 0..P-1 (the palette memberships the field carries), times the concept directions."""
    x = g.input("feature_map", F32, ["N", 256, 32, 32])
    m = g.input("token_mask", F32, ["N", 64])
    t = g.op("AveragePool", [x], kernel_shape=[4, 4], strides=[4, 4])
    t = g.op("Transpose", [g.op("Reshape", [t, g.const([0, 256, 64])])], perm=[0, 2, 1])  # (N,64,256)
    keep = g.op("Unsqueeze", [g.op("Sub", [g.fconst(np.ones(1, np.float32)), m]), g.const([2])])
    hist = g.op("ReduceSum", [g.op("Mul", [t, keep]), g.const([1])], keepdims=0)  # (N,256)
    hist = cut(g, hist, 0, P)  # an all-masked view gives zeros (l2norm guards the division)
    g.output(g.l2norm(g.linear_w(hist, E512)), "view_features", F32, ["N", 512])


# ---------------------------------------------------------------------------------------------
# The model set
# ---------------------------------------------------------------------------------------------
# (file stem, contract, variant, tokenizer, real builder, synthetic builder)
MODELS = [
    ("clip_image", "clip_image", "", None, build_clip_image,
     lambda g: syn_image_tower(g, CLIP_MEAN, CLIP_STD, E512, "image_features", 512)),
    ("clip_text", "clip_text", "", "clip", build_clip_text, syn_clip_text),
    ("depth_encoder", "depth_encoder", "", None, build_depth_encoder, syn_depth_encoder),
    ("text_encoder", "text_encoder", "r2r", "bert", build_text_encoder, syn_text_encoder),
    ("text_encoder_rxr", "text_encoder", "rxr", "xlmr", build_text_encoder, syn_text_encoder),
    ("waypoint_predictor", "waypoint_predictor", "", None, build_waypoint_predictor, syn_waypoint_predictor),
    ("panorama_encoder", "panorama_encoder", "", None, build_panorama_encoder, syn_panorama_encoder),
    ("planner", "planner", "", None, build_planner, syn_planner),
    ("semantic_encoder", "semantic_encoder", "", None, build_semantic_encoder, syn_semantic_encoder),
    ("mvtopo_fusion", "mvtopo_fusion", "late-max", None, build_mvtopo_fusion, syn_mvtopo_fusion),
    ("mvtopo_fusion_late_avg", "mvtopo_fusion", "late-avg", None,
     lambda g, c: build_mvtopo_fusion(g, c, "late", "avg"), lambda g: syn_mvtopo_fusion(g, "late", "avg")),
    ("mvtopo_fusion_early", "mvtopo_fusion", "early-max", None,
     lambda g, c: build_mvtopo_fusion(g, c, "early", "max"), lambda g: syn_mvtopo_fusion(g, "early", "max")),
    ("mvtopo_fusion_none", "mvtopo_fusion", "none", None,
     lambda g, c: build_mvtopo_fusion(g, c, "none"), lambda g: syn_mvtopo_fusion(g, "none")),
    ("mvtopo_panorama_encoder", "mvtopo_panorama_encoder", "", None, build_mvtopo_panorama_encoder,
     syn_mvtopo_panorama_encoder),
    ("dinov2", "dinov2", "", None, build_dinov2,
     lambda g: syn_image_tower(g, IMNET_MEAN, IMNET_STD, E768, "image_features", 768)),
    ("landmark_scorer", "landmark_scorer", "", None, build_landmark_scorer, syn_landmark_scorer),
    ("fild_waypoint_predictor", "fild_waypoint_predictor", "landmarks", None, build_fild_waypoint_predictor,
     syn_fild_waypoint_predictor),
    ("fild_waypoint_predictor_rgbd", "fild_waypoint_predictor", "rgbd", None,
     lambda g, c: build_fild_waypoint_predictor(g, c, False), lambda g: syn_fild_waypoint_predictor(g, False)),
    ("fild_planner", "fild_planner", "", None, lambda g, c: build_planner(g, c, True),
     lambda g: syn_planner(g, True)),
    # OVL-MAP: appended last so the seeds (by index) of every model above stay as they were
    ("lseg_image", "lseg_image", "", None, build_lseg_image, syn_lseg_image),
    ("ovl_waypoint", "ovl_waypoint", "", None, build_ovl_waypoint, syn_ovl_waypoint),
    ("ovl_waypoint_no_attention", "ovl_waypoint", "no-attention", None,
     lambda g, c: build_ovl_waypoint(g, c, "no-attention"), lambda g: syn_ovl_waypoint(g, "no-attention")),
    ("ovl_waypoint_rgbd", "ovl_waypoint", "rgbd", None,
     lambda g, c: build_ovl_waypoint(g, c, "rgbd"), lambda g: syn_ovl_waypoint(g, "rgbd")),
    ("pointgoal_policy", "pointgoal_policy", "", None, build_pointgoal_policy, syn_pointgoal_policy),
    ("ovl_velocity", "ovl_velocity", "", None, build_ovl_velocity, syn_ovl_velocity),
    # monoVLN: appended last, as OVL-MAP's, so every seed above stays
    ("mobilesam_image", "mobilesam_image", "", None, build_mobilesam_image, syn_mobilesam_image),
    ("mono_bev_waypoint", "mono_bev_waypoint", "", None, build_mono_bev_waypoint, syn_mono_bev_waypoint),
    ("mono_view_encoder", "mono_view_encoder", "ipc", None, build_mono_view_encoder, syn_mono_view_encoder),
    # Table 1's rows without IPC: a view encoder trained without the reconstruction task
    ("mono_view_encoder_plain", "mono_view_encoder", "plain", None, build_mono_view_encoder, syn_mono_view_encoder),
]


def build_one(stem, contract, variant, tok_kind, real, syn, size, out, seed):
    g = Graph(stem, seed)
    tok_json, tok_info = (TOKENIZERS[tok_kind]() if tok_kind else (None, None))
    if size == "synthetic":
        syn(g, tok_json) if tok_kind else syn(g)
    else:
        real(g, SIZES[size], tok_info) if tok_kind else real(g, SIZES[size])
    meta = {"vln.contract": contract, "vln.size": size, "vln.variant": variant or "default"}
    meta.update(getattr(g, "meta", {}))  # a builder's own keys (vln.state_size of the recurrent ones)
    if tok_kind:
        meta["vln.tokenizer"] = tok_kind
        meta["vln.pad_id"] = tok_info["pad_id"]
        V.write_json(tok_json, out / f"{stem}.tokenizer.json")
    save(g.model(meta), out / f"{stem}.onnx")
    return g.params


def build_broken(out):
    """Models that must be rejected (tests): a renamed input, a wrong shape, a NaN and an inf output."""
    out.mkdir(parents=True, exist_ok=True)
    tiny = SIZES["tiny"]
    g = Graph("renamed_input", 1)
    x = g.input("pixels", F32, ["N", 3, 224, 224])
    g.output(vit(g, x, tiny["vit"], 512, "clip"), "image_features", F32, ["N", 512])
    save(g.model({"vln.contract": "clip_image", "vln.size": "broken"}), out / "renamed_input.onnx")
    g = Graph("wrong_shape", 2)
    d = g.input("depth", F32, ["N", 128, 128, 1])
    x = g.op("AveragePool", [g.op("Transpose", [d], perm=[0, 3, 1, 2])], kernel_shape=[32, 32], strides=[32, 32])
    g.output(g.conv(x, 1, 128, 1, pad=0), "depth_features", F32, ["N", 128, 4, 4])
    save(g.model({"vln.contract": "depth_encoder", "vln.size": "broken"}), out / "wrong_shape.onnx")
    g = Graph("nan_output", 3)
    x = g.input("rgb", F32, ["N", 3, 224, 224])
    y = vit(g, x, tiny["vit"], 512, "clip")
    # sqrt of a negative number only for the first feature: one NaN per row
    neg = np.zeros((1, 512), np.float32)
    neg[0, 0] = -1e6
    y = g.op("Sqrt", [g.op("Add", [g.op("Abs", [y]), g.fconst(neg)])])
    g.output(y, "image_features", F32, ["N", 512])
    save(g.model({"vln.contract": "clip_image", "vln.size": "broken"}), out / "nan_output.onnx")
    g = Graph("inf_output", 4)
    x = g.input("rgb", F32, ["N", 3, 224, 224])
    y = vit(g, x, tiny["vit"], 512, "clip")
    # (|y| + 1) / 0 for the first feature only: one +inf per row
    den = np.ones((1, 512), np.float32)
    den[0, 0] = 0.0
    y = g.op("Div", [g.op("Add", [g.op("Abs", [y]), g.fconst(np.ones((1, 512), np.float32))]), g.fconst(den)])
    g.output(y, "image_features", F32, ["N", 512])
    save(g.model({"vln.contract": "clip_image", "vln.size": "broken"}), out / "inf_output.onnx")


def source_stamp(size):
    h = hashlib.sha256(size.encode())
    here = Path(__file__).resolve().parent
    for f in ("build_models.py", "models_graph.py", "models_vocab.py"):
        h.update((here / f).read_bytes())
    return h.hexdigest()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", default="tiny", choices=["tiny", "reference", "synthetic", "all"])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent.parent / "models"))
    ap.add_argument("--only", nargs="*", help="build only these model stems")
    ap.add_argument("--broken", action="store_true", help="also write OUT/broken/*.onnx for the tests")
    ap.add_argument("--force", action="store_true", help="rebuild even if the stamp is current")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    sizes = ["tiny", "synthetic", "reference"] if a.size == "all" else [a.size]
    for size in sizes:
        out = Path(a.out) / size
        out.mkdir(parents=True, exist_ok=True)
        stamp = out / ".stamp"
        want = source_stamp(size) + f" seed={a.seed}"
        if not a.only and not a.force and stamp.exists() and stamp.read_text() == want:
            print(f"build_models: {out} is current")
            continue
        for i, (stem, contract, variant, tok, real, syn) in enumerate(MODELS):
            if a.only and stem not in a.only:
                continue
            n = build_one(stem, contract, variant, tok, real, syn, size, out, a.seed * 1000 + i)
            print(f"build_models: {size}/{stem}.onnx ({n:,} parameters)", flush=True)
        V.write_json({"entries": [{"name": n, "rgb": list(c)} for n, c in PAL]}, out / "palette.json")
        if not a.only:
            stamp.write_text(want)
    if a.broken:
        build_broken(Path(a.out) / "broken")
        print(f"build_models: {Path(a.out) / 'broken'}")


if __name__ == "__main__":
    main()
