"""One small PyTorch module per vln module contract (docs/models.md, src/models/contract.rs).

Every module's forward takes the contract's inputs in the contract's order (optional inputs
last, present or not by variant) and returns its outputs in order; `input_names` lists the
inputs a module has. Internal widths are 16-192; the contract's fixed sizes (512 CLIP, 768
hidden, 128 x 4 x 4 depth, 64 x 14 x 14 semantic, 120 x 12 heatmap) come from a final layer.
Training heads (the tasks of docs/training.md that are not part of a contract) live outside
these modules, so the exported state dict is exactly the module's.

STEMS maps each model file name (<stem>.onnx) to its contract, variant, module class and
architecture; `build(stem, arch)` makes the module. SETS are the training units (one
checkpoint folder each, target/train/ckpt/<set>/<stem>.pt, written and read by `save_ckpt` /
`load_ckpt`); FOLDERS the exported tree, one folder per agent variant, each file coming from
one set (models/trained/<folder>/<stem>.onnx, shared files as relative symlinks).
"""
import json
import sys
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from .nn import (Attention, Block, FeedForward, GraphLayer, additive_mask, conv_bn, l2norm, lengths_mask,
                 neighbour_mask, positions, stage)

SCRIPTS = Path(__file__).resolve().parent.parent
if str(SCRIPTS) not in sys.path:
    sys.path.insert(0, str(SCRIPTS))

CKPT_FORMAT = "vlntrain/1"


# -------------------------------------------------------------------------------------------
# Image and depth encoders
# -------------------------------------------------------------------------------------------
class ClipImage(nn.Module):
    """clip_image: (N,3,224,224) CLIP-normalised -> (N,512), L2-normalised. A ResNet-style CNN
    (stride-4 patch stem, three stride-2 stages to 7 x 7), global average pool, linear to 512."""
    input_names = ("rgb",)

    def __init__(self, widths=(32, 64, 96, 128), blocks=1, out=512):
        super().__init__()
        w = list(widths)
        self.stem = conv_bn(3, w[0], 4, 4, 0)
        self.stages = nn.Sequential(*[stage(a, b, 2, blocks) for a, b in zip(w[:-1], w[1:])])
        self.proj = nn.Linear(w[-1], out)

    def trunk(self, rgb):
        return self.stages(self.stem(rgb))

    def forward(self, rgb):
        return l2norm(self.proj(self.trunk(rgb).mean((2, 3))))


class DinoV2(nn.Module):
    """dinov2: (N,3,224,224) ImageNet-normalised -> (N,768): a convolutional stem to 14 x 14
    patch tokens (as ViT-B/14's 16 x 16 grid, coarser), pre-LN transformer layers, the mean of
    the patch tokens (FILD-Nav Eq. 7's AP, folded into the export), linear to 768."""
    input_names = ("rgb",)

    def __init__(self, stem=(32, 64), width=96, layers=2, heads=4, ff=192, dropout=0.0, out=768):
        super().__init__()
        s = list(stem)
        self.stem = nn.Sequential(conv_bn(3, s[0], 4, 4, 0), conv_bn(s[0], s[1], 3, 2), conv_bn(s[1], width, 3, 2))
        self.pos = nn.Parameter(torch.randn(1, 196, width) * 0.02)
        self.blocks = nn.ModuleList([Block(width, heads, ff, dropout, pre_ln=True) for _ in range(layers)])
        self.ln = nn.LayerNorm(width)
        self.proj = nn.Linear(width, out)

    def tokens(self, rgb):
        x = self.stem(rgb).flatten(2).transpose(1, 2) + self.pos  # (N,196,w)
        for b in self.blocks:
            x = b(x)
        return self.ln(x)

    def forward(self, rgb):
        return self.proj(self.tokens(rgb).mean(1))


class SemanticEncoder(nn.Module):
    """semantic_encoder: (N,3,224,224) ImageNet-normalised -> (N,64,14,14): a small ResNet
    segmentation encoder, 1/32 features upsampled onto the 1/16 ones (a skip), 3x3 conv, ReLU
    (MV-Topo's ResNet-18 segmentation network's last feature layer, at 1/16)."""
    input_names = ("rgb",)

    def __init__(self, widths=(32, 48, 64, 96), blocks=1, out=64):
        super().__init__()
        w = list(widths)
        self.stem = conv_bn(3, w[0], 4, 4, 0)            # 56
        self.s1 = stage(w[0], w[1], 2, blocks)            # 28
        self.s2 = stage(w[1], w[2], 2, blocks)            # 14
        self.s3 = stage(w[2], w[3], 2, blocks)            # 7
        self.lat3 = nn.Conv2d(w[3], out, 1)
        self.lat2 = nn.Conv2d(w[2], out, 1)
        self.fuse = nn.Conv2d(out, out, 3, 1, 1)

    def forward(self, rgb):
        f2 = self.s2(self.s1(self.stem(rgb)))
        f3 = self.s3(f2)
        up = F.interpolate(self.lat3(f3), scale_factor=2.0, mode="nearest")
        return F.relu(self.fuse(F.relu(up + self.lat2(f2))))


class DepthEncoder(nn.Module):
    """depth_encoder: (N,256,256,1) normalised depth -> (N,128,4,4), ReLU'd (as DD-PPO's
    compression layer): 2x average pool (as habitat's ResNetEncoder), 5x5 stride-2 stem, four
    stride-2 residual stages to 4 x 4, 3x3 conv to 128."""
    input_names = ("depth",)

    def __init__(self, widths=(16, 32, 64, 96, 128), blocks=1, out=128):
        super().__init__()
        w = list(widths)
        self.stem = conv_bn(1, w[0], 5, 2)               # 64
        self.stages = nn.Sequential(*[stage(a, b, 2, blocks) for a, b in zip(w[:-1], w[1:])])  # 4
        self.compression = conv_bn(w[-1], out, 3)

    def forward(self, depth):
        x = F.avg_pool2d(depth.permute(0, 3, 1, 2), 2)
        return self.compression(self.stages(self.stem(x)))


# -------------------------------------------------------------------------------------------
# Text encoders
# -------------------------------------------------------------------------------------------
class ClipText(nn.Module):
    """clip_text: (N,77) CLIP BPE ids -> (N,512), L2-normalised. Pre-LN causal transformer,
    pooled at the end token (the highest id, ArgMax, as CLIP), linear to 512."""
    input_names = ("input_ids",)

    def __init__(self, vocab, width=128, layers=2, heads=4, ff=256, dropout=0.0, ctx=77, out=512):
        super().__init__()
        self.ctx = ctx
        self.tok = nn.Embedding(vocab, width)
        self.pos = nn.Parameter(torch.randn(ctx, width) * 0.01)
        self.blocks = nn.ModuleList([Block(width, heads, ff, dropout, pre_ln=True) for _ in range(layers)])
        self.ln = nn.LayerNorm(width)
        self.proj = nn.Linear(width, out, bias=False)
        self.register_buffer("causal", torch.full((ctx, ctx), -10000.0).triu(1), persistent=False)

    def forward(self, input_ids):
        """(N, 77) ids; training may pass fewer than 77 columns (the ids up to the last end
        token): with the causal mask and end-token pooling the result is the same."""
        t = input_ids.shape[1]
        x = self.tok(input_ids) + self.pos[:t]
        m = self.causal[:t, :t].to(x.dtype)
        for b in self.blocks:
            x = b(x, m)
        x = self.ln(x)
        eot = input_ids.argmax(-1)
        sel = (positions(input_ids) == eot[:, None]).to(x.dtype)
        return l2norm(self.proj((sel[:, :, None] * x).sum(1)))


class TextEncoder(nn.Module):
    """text_encoder (R2R: BERT WordPiece ids; RxR: the XLM-R style ids): (B,T) -> (B,T,768).
    BERT-style: token + position (+ one token type) embeddings, LayerNorm, post-LN layers with
    the attention mask, linear to 768."""
    input_names = ("input_ids", "attention_mask")

    def __init__(self, vocab, width=192, layers=3, heads=6, ff=384, dropout=0.1, max_positions=512, out=768):
        super().__init__()
        self.max_positions = max_positions
        self.tok = nn.Embedding(vocab, width)
        self.pos = nn.Embedding(max_positions, width)
        self.ln = nn.LayerNorm(width)
        self.drop = nn.Dropout(dropout)
        self.blocks = nn.ModuleList([Block(width, heads, ff, dropout) for _ in range(layers)])
        self.proj = nn.Linear(width, out)

    def forward(self, input_ids, attention_mask):
        p = torch.clamp(positions(input_ids), max=self.max_positions - 1)
        x = self.drop(self.ln(self.tok(input_ids) + self.pos(p)))
        m = additive_mask(attention_mask, x.dtype)
        for b in self.blocks:
            x = b(x, m)
        return self.proj(x)


# -------------------------------------------------------------------------------------------
# Waypoint predictors
# -------------------------------------------------------------------------------------------
class _WaypointHead(nn.Module):
    """Transformer over the 12 views with attention to the neighbouring views (+-1), then per
    view Linear, ReLU, Linear to 10 angle bins x 12 distance bins: rows view*10 + k (CWP's
    TRM_net before its roll by 5 rows, which vln's pipeline does)."""

    def __init__(self, width, layers, heads, ff, dropout):
        super().__init__()
        self.blocks = nn.ModuleList([Block(width, heads, ff, dropout) for _ in range(layers)])
        self.cls = nn.Sequential(nn.Linear(width, width), nn.ReLU(), nn.Linear(width, 120))
        self.register_buffer("nmask", neighbour_mask(), persistent=False)

    def forward(self, x):
        m = self.nmask.to(x.dtype)
        for b in self.blocks:
            x = b(x, m)
        y = self.cls(x)  # (B,12,120): 10 angle bins x 12 distance bins per view
        return y.reshape(y.shape[0], 120, 12)


class WaypointPredictor(nn.Module):
    """waypoint_predictor: depth features of the 12 views (B,12,128,4,4) -> logits (B,120,12).
    ETPNav/CWP's BinaryDistPredictor_TRM: per view Linear(2048, w) + ReLU, transformer with
    neighbour attention, classifier."""
    input_names = ("depth_features",)

    def __init__(self, width=128, layers=2, heads=4, ff=256, dropout=0.1):
        super().__init__()
        self.fc = nn.Sequential(nn.Linear(2048, width), nn.ReLU())
        self.head = _WaypointHead(width, layers, heads, ff, dropout)

    def forward(self, depth_features):
        return self.head(self.fc(depth_features.flatten(2)))


class FildWaypointPredictor(nn.Module):
    """fild_waypoint_predictor: FILD-Nav Eq. 7, LN(Lin(AP(F_RGB))) + LN(Lin(F_D)) +
    LN(Lin(F_U)) per view (AP of DINOv2's patches is in the dinov2 export; the depth map enters
    flattened, as in CWP's predictor, since its average would drop the directions within the
    view that the heatmap resolves), then 3 layers x 12 heads with attention to neighbouring
    sectors. Variant `rgbd`: no landmark input (FILD-Nav Table 3 row 1)."""

    def __init__(self, width=144, layers=3, heads=12, ff=288, dropout=0.1, landmark=True):
        super().__init__()
        self.landmark = landmark
        self.rgb = nn.Linear(768, width)
        self.rgb_ln = nn.LayerNorm(width)
        self.depth = nn.Linear(2048, width)
        self.depth_ln = nn.LayerNorm(width)
        if landmark:
            self.lm = nn.Linear(512, width)
            self.lm_ln = nn.LayerNorm(width)
        self.drop = nn.Dropout(dropout)
        self.head = _WaypointHead(width, layers, heads, ff, dropout)

    @property
    def input_names(self):
        return ("rgb", "depth_features", "landmark") if self.landmark else ("rgb", "depth_features")

    def forward(self, rgb, depth_features, landmark=None):
        x = self.rgb_ln(self.rgb(self.drop(rgb))) + self.depth_ln(self.depth(depth_features.flatten(2)))
        if self.landmark:
            x = x + self.lm_ln(self.lm(self.drop(landmark)))
        return self.head(x)


# -------------------------------------------------------------------------------------------
# Panorama encoders, MV-Topo fusion
# -------------------------------------------------------------------------------------------
class _PanoTail(nn.Module):
    """Angle and nav-type embeddings, LayerNorm, post-LN layers with the length mask, linear to 768."""

    def __init__(self, width, layers, heads, ff, dropout, out=768):
        super().__init__()
        self.angle = nn.Linear(4, width)
        self.angle_ln = nn.LayerNorm(width)
        self.nav = nn.Embedding(3, width)  # 0 padding, 1 candidate, 2 other
        self.ln = nn.LayerNorm(width)
        self.drop = nn.Dropout(dropout)
        self.blocks = nn.ModuleList([Block(width, heads, ff, dropout) for _ in range(layers)])
        self.proj = nn.Linear(width, out)

    def forward(self, x, angle, nav_types, lengths):
        x = x + self.angle_ln(self.angle(angle)) + self.nav(nav_types)
        x = self.drop(self.ln(x))
        m = additive_mask(lengths_mask(lengths, nav_types), x.dtype)
        for b in self.blocks:
            x = b(x, m)
        return self.proj(x)


class PanoramaEncoder(nn.Module):
    """panorama_encoder: ETPNav's panorama embedding (LN(Lin(rgb)) + LN(Lin(depth)) + LN(Lin(angle))
    + nav-type embedding) and its 2 panorama layers over the step's tokens (B,L) -> (B,L,768)."""
    input_names = ("rgb", "depth", "angle", "nav_types", "lengths")

    def __init__(self, width=192, layers=2, heads=6, ff=384, dropout=0.1):
        super().__init__()
        self.rgb = nn.Linear(512, width)
        self.rgb_ln = nn.LayerNorm(width)
        self.depth = nn.Linear(128, width)
        self.depth_ln = nn.LayerNorm(width)
        self.tail = _PanoTail(width, layers, heads, ff, dropout)

    def forward(self, rgb, depth, angle, nav_types, lengths):
        x = self.rgb_ln(self.rgb(rgb)) + self.depth_ln(self.depth(depth))
        return self.tail(x, angle, nav_types, lengths)


class MvTopoPanoramaEncoder(nn.Module):
    """mvtopo_panorama_encoder: the panorama encoder over fused view features (B,L,768)."""
    input_names = ("visual", "angle", "nav_types", "lengths")

    def __init__(self, width=192, layers=2, heads=6, ff=384, dropout=0.1):
        super().__init__()
        self.visual = nn.Linear(768, width)
        self.visual_ln = nn.LayerNorm(width)
        self.tail = _PanoTail(width, layers, heads, ff, dropout)

    def forward(self, visual, angle, nav_types, lengths):
        return self.tail(self.visual_ln(self.visual(visual)), angle, nav_types, lengths)


class MvTopoFusion(nn.Module):
    """mvtopo_fusion, MV-Topo Eq. 1-3, with the 768-d output as a last projection (so the
    internal width stays small): per view

      late (`late-max`, the paper; `late-avg`, Table III): separate encoders per modality,
          v = Lin(LN(Lin(AP(f_d))) + LN(Lin(Drop(f_r))) + LN(Lin(Drop(P(f_s)))))
          with P = max or average pooling of the 14 x 14 semantic map;
      early (`early-max`, Table II): the pooled features fused *before* one shared encoder,
          v = Lin(LN(Lin([AP(f_d); Drop(f_r); MP(f_s)])))
          i.e. the max-pooled semantic vector is concatenated with RGB and depth and encoded
          jointly (one projection, one normalisation), where late fusion encodes and normalises
          each modality on its own and sums. Pooling before fusing keeps the variant a function
          of max-pooled semantics only, so training on the step shards' `view_sem_max` (a 1 x 1
          map) is exact, as it is for late-max / late-avg;
      none (Table II, RGB and depth only): v = Lin(LN(Lin(AP(f_d))) + LN(Lin(Drop(f_r)))),
          no `semantic` input.

    AP of the depth map is exact on the step shards' `view_depth` given as a 1 x 1 map."""

    def __init__(self, fusion="late", pool="max", width=64, dropout=0.1, out=768):
        super().__init__()
        assert fusion in ("late", "early", "none") and pool in ("max", "avg"), (fusion, pool)
        assert fusion != "early" or pool == "max", "early fusion is early-max"
        self.fusion, self.pool = fusion, pool
        self.drop = nn.Dropout(dropout)
        if fusion in ("late", "none"):
            self.depth = nn.Linear(128, width)
            self.depth_ln = nn.LayerNorm(width)
            self.rgb = nn.Linear(512, width)
            self.rgb_ln = nn.LayerNorm(width)
        if fusion == "late":
            self.sem = nn.Linear(64, width)
            self.sem_ln = nn.LayerNorm(width)
        if fusion == "early":
            self.enc = nn.Linear(128 + 512 + 64, width)
            self.enc_ln = nn.LayerNorm(width)
        self.proj = nn.Linear(width, out)

    @property
    def input_names(self):
        return ("rgb", "depth") if self.fusion == "none" else ("rgb", "depth", "semantic")

    def pooled(self, semantic):
        return semantic.amax((2, 3)) if self.pool == "max" else semantic.mean((2, 3))

    def forward(self, rgb, depth, semantic=None):
        d = depth.mean((2, 3))
        if self.fusion == "early":
            v = self.enc_ln(self.enc(torch.cat([d, self.drop(rgb), self.pooled(semantic)], -1)))
        else:
            v = self.depth_ln(self.depth(d)) + self.rgb_ln(self.rgb(self.drop(rgb)))
            if self.fusion == "late":
                v = v + self.sem_ln(self.sem(self.drop(self.pooled(semantic))))
        return self.proj(v)


# -------------------------------------------------------------------------------------------
# Planners, landmark scorer
# -------------------------------------------------------------------------------------------
class Planner(nn.Module):
    """planner (and fild_planner with `landmark=True`): ETPNav's global branch. Node input
    LN(Lin(img)) + step embedding (100, clamped) + LN(Lin(pos_fts)) (+ LN(Lin(landmark)) for
    FILD-Nav's landmark-enhanced node encoding); graph-aware cross-modal layers (cross-attention
    to the text, self-attention with Linear(1,1)(pair_dists) added to the scores, feed-forward);
    ETPNav's prediction head (Linear, ReLU, LN, Linear); logits -inf at visited and padded nodes.

    `text_side` (the text projection and each layer's keys/values) depends on the text only,
    so training computes it once per episode and gathers it per step."""

    def __init__(self, width=192, layers=3, heads=6, ff=384, dropout=0.1, landmark=False, steps=100):
        super().__init__()
        self.landmark, self.steps = landmark, steps
        self.txt = nn.Linear(768, width)
        self.txt_ln = nn.LayerNorm(width)
        self.img = nn.Linear(768, width)
        self.img_ln = nn.LayerNorm(width)
        self.pos = nn.Linear(7, width)
        self.pos_ln = nn.LayerNorm(width)
        self.step = nn.Embedding(steps, width)
        if landmark:
            self.lm = nn.Linear(512, width)
            self.lm_ln = nn.LayerNorm(width)
        self.in_ln = nn.LayerNorm(width)
        self.drop = nn.Dropout(dropout)
        self.sprel = nn.Linear(1, 1)
        self.layers = nn.ModuleList([GraphLayer(width, heads, ff, dropout) for _ in range(layers)])
        self.head = nn.Sequential(nn.Linear(width, width), nn.ReLU(), nn.LayerNorm(width), nn.Linear(width, 1))

    @property
    def input_names(self):
        base = ("txt_embeds", "txt_masks", "gmap_step_ids", "gmap_img_embeds", "gmap_pos_fts", "gmap_masks",
                "gmap_visited_masks", "gmap_pair_dists")
        return base + ("gmap_landmark_fts",) if self.landmark else base

    def text_side(self, txt_embeds, txt_masks):
        t = self.txt_ln(self.txt(txt_embeds))
        return [lyr.cross.kv(t) for lyr in self.layers], additive_mask(txt_masks, t.dtype)

    def graph_logits(self, kvs, txt_add, step_ids, img, pos, masks, pair_dists, landmark=None):
        steps = torch.clamp(step_ids, min=0, max=self.steps - 1)
        x = self.img_ln(self.img(img)) + self.step(steps) + self.pos_ln(self.pos(pos))
        if self.landmark:
            x = x + self.lm_ln(self.lm(landmark))
        x = self.drop(self.in_ln(x))
        sprels = self.sprel(pair_dists.unsqueeze(-1)).squeeze(-1).unsqueeze(1)  # (B,1,N,N)
        node_add = additive_mask(masks, x.dtype) + sprels
        for lyr, kv in zip(self.layers, kvs):
            x = lyr(x, kv, txt_add, node_add)
        return self.head(x).squeeze(-1)

    @staticmethod
    def mask(logits, masks, visited):
        bad = (visited != 0) | (masks == 0)
        return torch.where(bad, torch.full_like(logits, float("-inf")), logits)

    def forward(self, txt_embeds, txt_masks, gmap_step_ids, gmap_img_embeds, gmap_pos_fts, gmap_masks,
                gmap_visited_masks, gmap_pair_dists, gmap_landmark_fts=None):
        kvs, txt_add = self.text_side(txt_embeds, txt_masks)
        lg = self.graph_logits(kvs, txt_add, gmap_step_ids, gmap_img_embeds, gmap_pos_fts, gmap_masks,
                               gmap_pair_dists, gmap_landmark_fts)
        return self.mask(lg, gmap_masks, gmap_visited_masks)


class LandmarkScorer(nn.Module):
    """landmark_scorer, FILD-Nav's E_l: F_S = Dropout(LN(ReLU(Linear([instruction; observation]))))
    (B,512); scores = cos(F_S, landmark) (B,K) (Eq. 4; a zero landmark scores 0). `rank`: the
    Linear(1024, 512) factored through `rank` dimensions (Linear(1024, rank), Linear(rank, 512):
    the same function class restricted to rank <= `rank`, a quarter of the parameters at 128);
    None keeps the full Linear."""
    input_names = ("text_features", "image_features", "landmark_features")

    def __init__(self, dropout=0.1, dim=512, rank=None):
        super().__init__()
        self.fc = nn.Linear(2 * dim, dim) if rank is None else \
            nn.Sequential(nn.Linear(2 * dim, rank, bias=False), nn.Linear(rank, dim))
        self.ln = nn.LayerNorm(dim)
        self.drop = nn.Dropout(dropout)

    def forward(self, text_features, image_features, landmark_features):
        fs = self.drop(self.ln(F.relu(self.fc(torch.cat([text_features, image_features], -1)))))
        scores = (l2norm(fs)[:, None, :] * l2norm(landmark_features)).sum(-1)
        return fs, scores


# -------------------------------------------------------------------------------------------
# Defined and export-checked, not trained (UNTRAINED below): OVL-MAP's and monoVLN's modules
# -------------------------------------------------------------------------------------------
class LSTMCell(nn.Module):
    """One LSTM step (PyTorch's gate order i, f, g, o) from two Linear layers: nn.LSTMCell's
    aten::lstm_cell has no TorchScript ONNX export."""

    def __init__(self, din, state):
        super().__init__()
        self.ih = nn.Linear(din, 4 * state)
        self.hh = nn.Linear(state, 4 * state, bias=False)

    def forward(self, x, h, c):
        i, f, g, o = (self.ih(x) + self.hh(h)).chunk(4, -1)
        c2 = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        return torch.sigmoid(o) * torch.tanh(c2), c2


class GRUCell(nn.Module):
    """One GRU step (PyTorch's formulation: r gates the hidden part of n)."""

    def __init__(self, din, state):
        super().__init__()
        self.ih = nn.Linear(din, 3 * state)
        self.hh = nn.Linear(state, 3 * state)

    def forward(self, x, h):
        xr, xz, xn = self.ih(x).chunk(3, -1)
        hr, hz, hn = self.hh(h).chunk(3, -1)
        r, z = torch.sigmoid(xr + hr), torch.sigmoid(xz + hz)
        n = torch.tanh(xn + r * hn)
        return (1.0 - z) * n + z * h


def polar(pg):
    """(B,2) (distance, angle) -> (B,3) (distance, cos, sin), as habitat embeds a point goal."""
    return torch.cat([pg[:, :1], torch.cos(pg[:, 1:2]), torch.sin(pg[:, 1:2])], -1)


class LayerNorm2d(nn.Module):
    """LayerNorm over the channels of every pixel of (N,C,H,W) (SAM's neck)."""

    def __init__(self, c, eps=1e-6):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(c))
        self.bias = nn.Parameter(torch.zeros(c))
        self.eps = eps

    def forward(self, x):
        u = x.mean(1, keepdim=True)
        s = ((x - u) ** 2).mean(1, keepdim=True)
        return (x - u) * torch.rsqrt(s + self.eps) * self.weight[:, None, None] + self.bias[:, None, None]


class LsegImage(nn.Module):
    """lseg_image: (N,3,224,224) LSeg-normalised -> (N,512,H,W) pixel embeddings, L2-normalised
    per pixel (LSeg, Li et al. 2022, Sec. 3: a ViT image encoder, DPT's reassemble and fusion
    decoder, a 1x1 projection to CLIP's 512-d text space, normalised before the dot product with
    the label features). In miniature: 16 x 16 patches (a conv, as ViT's patch embedding) to a
    14 x 14 grid, pre-LN transformer layers (ViT-L/16's 24 in LSeg), DPT's reassemble of the
    patch tokens (readout "ignore") to a map, `ups` fusion stages of x2 bilinear upsampling +
    a residual conv unit, the 512-d projection. H = W = 14 * 2**ups (LSeg: 112 = 224 / 2;
    default 56)."""
    input_names = ("rgb",)

    def __init__(self, width=64, layers=2, heads=4, ff=128, patch=16, head=32, ups=2, out=512):
        super().__init__()
        self.side = 224 // patch
        self.patch = nn.Conv2d(3, width, patch, patch)
        self.pos = nn.Parameter(torch.randn(1, self.side * self.side, width) * 0.02)
        self.blocks = nn.ModuleList([Block(width, heads, ff, 0.0, pre_ln=True) for _ in range(layers)])
        self.ln = nn.LayerNorm(width)
        self.reassemble = nn.Conv2d(width, head, 1)
        self.fuse = nn.ModuleList([nn.Sequential(nn.Conv2d(head, head, 3, 1, 1), nn.ReLU(), nn.Conv2d(head, head, 3, 1, 1))
                                   for _ in range(ups)])
        self.proj = nn.Conv2d(head, out, 1)

    def forward(self, rgb):
        x = self.patch(rgb).flatten(2).transpose(1, 2) + self.pos  # (N,196,w)
        for b in self.blocks:
            x = b(x)
        x = self.ln(x)
        y = self.reassemble(x.transpose(1, 2).reshape(-1, x.shape[2], self.side, self.side))
        for f in self.fuse:  # DPT fusion: x2 bilinear, residual conv unit
            y = F.interpolate(y, scale_factor=2.0, mode="bilinear", align_corners=True)
            y = F.relu(y + f(y))
        y = self.proj(y)
        return y * torch.rsqrt((y * y).sum(1, keepdim=True) + 1e-12)


class OvlWaypoint(nn.Module):
    """ovl_waypoint, OVL-MAP Sec. III-C (Eq. 6-7): map cells Linear(512, w) as queries of a
    cross-modal transformer layer over the instruction (text K and V, masked), M~ = LN(M +
    Attn(Q=M, K=V=I)), LN(M~ + FFN); region pooling as attention pooling over the observed cells
    (map_mask); f_r = ReLU(Lin(rgb)), f_d = ReLU(Lin(depth)); an LSTM step over [pooled map;
    f_r; f_d] (Eq. 6); the sub-goal y = W_a h + b_a (Eq. 7, (forward, left) metres) and the
    episode's STOP logit from h. State S = `state` (h and c each)."""
    input_names = ("map_features", "map_mask", "txt_embeds", "txt_masks", "rgb_features", "depth_features", "h", "c")

    def __init__(self, width=64, heads=4, ff=128, proj=64, state=96):
        super().__init__()
        self.state_size = state
        self.map = nn.Linear(512, width)
        self.cross = Attention(width, heads, ctx_width=768)
        self.ln1 = nn.LayerNorm(width)
        self.ff = FeedForward(width, ff)
        self.ln2 = nn.LayerNorm(width)
        self.pool = nn.Linear(width, 1)
        self.rgb = nn.Linear(512, proj)
        self.depth = nn.Linear(2048, proj)
        self.lstm = LSTMCell(width + 2 * proj, state)
        self.waypoint = nn.Linear(state, 2)
        self.stop = nn.Linear(state, 1)

    def forward(self, map_features, map_mask, txt_embeds, txt_masks, rgb_features, depth_features, h, c):
        m = self.map(map_features.reshape(map_features.shape[0], -1, 512))  # (B,G*G,w)
        t = self.ln1(m + self.cross(m, ctx=txt_embeds, add_mask=additive_mask(txt_masks, m.dtype)))
        t = self.ln2(t + self.ff(t))
        seen = map_mask.reshape(map_mask.shape[0], -1).to(t.dtype)
        # unobserved cells out (exactly -10000, not added to the score: a map with nothing observed
        # pools uniformly, the same in float32 and float64)
        sc = self.pool(t).squeeze(-1)
        a = torch.softmax(torch.where(seen > 0, sc, torch.full_like(sc, -10000.0)), -1)
        pooled = (a.unsqueeze(-1) * t).sum(1)
        x = torch.cat([pooled, F.relu(self.rgb(rgb_features)), F.relu(self.depth(depth_features.flatten(1)))], -1)
        h2, c2 = self.lstm(x, h, c)
        return self.waypoint(h2), self.stop(h2), h2, c2


class PointGoalPolicy(nn.Module):
    """pointgoal_policy: DD-PPO's point-goal policy (Wijmans et al. 2020) in habitat's
    PointNavBaselineNet shape: 2x average-pooled depth through SimpleCNN (8/4, 4/2, 3/1 convs,
    ReLU, Linear), the goal as (distance, cos, sin) through a Linear, the previous action
    embedded (0 start, 1 + action), one GRU step (DD-PPO's 2-layer LSTM has two state tensors;
    the contract's one `rnn_state` is a GRU's), logits over STOP, FORWARD, LEFT, RIGHT."""
    input_names = ("depth", "pointgoal", "prev_action", "rnn_state")

    def __init__(self, ch=(16, 32, 16), feat=128, emb=16, state=128):
        super().__init__()
        a, b, c = ch
        self.state_size = state
        self.cnn = nn.Sequential(nn.Conv2d(1, a, 8, 4), nn.ReLU(), nn.Conv2d(a, b, 4, 2), nn.ReLU(),
                                 nn.Conv2d(b, c, 3, 1), nn.ReLU())  # 128 -> 31 -> 14 -> 12
        self.visual = nn.Linear(c * 12 * 12, feat)
        self.goal = nn.Linear(3, emb)
        self.action = nn.Embedding(5, emb)
        self.gru = GRUCell(feat + 2 * emb, state)
        self.logits = nn.Linear(state, 4)

    def forward(self, depth, pointgoal, prev_action, rnn_state):
        x = self.cnn(F.avg_pool2d(depth.permute(0, 3, 1, 2), 2))
        v = F.relu(self.visual(x.flatten(1)))
        h = self.gru(torch.cat([v, self.goal(polar(pointgoal)), self.action(prev_action)], -1), rnn_state)
        return self.logits(h), h


class OvlVelocity(nn.Module):
    """ovl_velocity, OVL-MAP's low-level policy (Robo-VLN's executor, Eq. 10-11): an LSTM step
    over [f_r; f_d; a_t^h] (f_r, f_d: ReLU(Lin) of the CLIP and depth features, a_t^h the
    sub-goal as (distance, cos, sin) through Linear + ReLU), then a sigmoid head over [h_t^l;
    a_{t-1}^l] giving (linear, angular) velocity in [0, 1] and the sub-goal's stop probability."""
    input_names = ("rgb_features", "depth_features", "subgoal", "prev_velocity", "h", "c")

    def __init__(self, proj=64, emb=16, state=96):
        super().__init__()
        self.state_size = state
        self.rgb = nn.Linear(512, proj)
        self.depth = nn.Linear(2048, proj)
        self.subgoal = nn.Linear(3, emb)
        self.lstm = LSTMCell(2 * proj + emb, state)
        self.head = nn.Linear(state + 2, 3)

    def forward(self, rgb_features, depth_features, subgoal, prev_velocity, h, c):
        x = torch.cat([F.relu(self.rgb(rgb_features)), F.relu(self.depth(depth_features.flatten(1))),
                       F.relu(self.subgoal(polar(subgoal)))], -1)
        h2, c2 = self.lstm(x, h, c)
        y = torch.sigmoid(self.head(torch.cat([h2, prev_velocity], -1)))
        return y[:, :2], y[:, 2:], h2, c2


class MBConv(nn.Module):
    """TinyViT's MBConv: 1x1 expand, 3x3 depthwise, 1x1 project (Conv + BN each), residual."""

    def __init__(self, c, expand=2):
        super().__init__()
        e = c * expand
        self.body = nn.Sequential(nn.Conv2d(c, e, 1, bias=False), nn.BatchNorm2d(e), nn.GELU(),
                                  nn.Conv2d(e, e, 3, 1, 1, groups=e, bias=False), nn.BatchNorm2d(e), nn.GELU(),
                                  nn.Conv2d(e, c, 1, bias=False), nn.BatchNorm2d(c))

    def forward(self, x):
        return F.gelu(x + self.body(x))


class WindowBlock(nn.Module):
    """TinyViT's attention block on a (N,C,64,64) map: pre-LN attention within `window` x
    `window` windows, a residual depthwise 3x3 conv (TinyViT's local conv), pre-LN MLP."""

    def __init__(self, c, heads, ff, window=8, side=64):
        super().__init__()
        self.c, self.w, self.nw, self.side = c, window, side // window, side  # Python ints: fixed sizes in the file
        self.ln1 = nn.LayerNorm(c)
        self.attn = Attention(c, heads)
        self.local = nn.Sequential(nn.Conv2d(c, c, 3, 1, 1, groups=c, bias=False), nn.BatchNorm2d(c))
        self.ln2 = nn.LayerNorm(c)
        self.ff = FeedForward(c, ff)

    def forward(self, x):
        n, c, w, nw, s = x.shape[0], self.c, self.w, self.nw, self.side
        t = x.reshape(n, c, nw, w, nw, w).permute(0, 2, 4, 3, 5, 1).reshape(n * nw * nw, w * w, c)  # windows
        t = t + self.attn(self.ln1(t))
        x = t.reshape(n, nw, nw, w, w, c).permute(0, 5, 1, 3, 2, 4).reshape(n, c, s, s)
        x = x + self.local(x)
        t = x.reshape(n, c, s * s).transpose(1, 2)
        t = t + self.ff(self.ln2(t))
        return t.transpose(1, 2).reshape(n, c, s, s)


class MobileSamImage(nn.Module):
    """mobilesam_image: (N,3,1024,1024) ImageNet-normalised -> (N,256,64,64): MobileSAM's image
    encoder (Zhang et al. 2023: TinyViT-5M distilled from SAM's ViT-H, then SAM's neck) in
    miniature. TinyViT's patch embedding is two stride-2 3x3 convs (1/4); here a 4 x 4
    stride-4 conv does it in one step, then a stride-2 conv to 1/8 (the early downsampling keeps
    1024 x 1024 cheap), an MBConv stage, patch merging (stride-2 conv) to the 64 x 64 grid (1/16,
    where MobileSAM keeps its last stages), window-attention blocks (8 x 8 windows, TinyViT's
    local conv), and SAM's neck: 1x1 conv to 256, LayerNorm2d, 3x3 conv, LayerNorm2d (256 wide
    at every preset: the contract's channels)."""
    input_names = ("rgb",)

    def __init__(self, ch=(16, 32, 64), mbconv=1, blocks=1, heads=4, ff=128, neck=256):
        super().__init__()
        a, b, c = ch
        self.embed = nn.Sequential(conv_bn(3, a, 4, 4, 0), conv_bn(a, b, 3, 2))  # 256, 128
        self.conv_stage = nn.Sequential(*[MBConv(b) for _ in range(mbconv)])
        self.merge = conv_bn(b, c, 3, 2)  # 64
        self.blocks = nn.ModuleList([WindowBlock(c, heads, ff) for _ in range(blocks)])
        self.neck = nn.Sequential(nn.Conv2d(c, neck, 1, bias=False), LayerNorm2d(neck),
                                  nn.Conv2d(neck, neck, 3, 1, 1, bias=False), LayerNorm2d(neck))

    def forward(self, rgb):
        x = self.merge(self.conv_stage(self.embed(rgb)))
        for blk in self.blocks:
            x = blk(x)
        return self.neck(x)


class UNet(nn.Module):
    """A two-level U-Net on 192 x 192 (down 96, 48; up with skip concatenation)."""

    def __init__(self, cin, w, cout):
        super().__init__()
        self.e1 = conv_bn(cin, w, 3)
        self.e2 = conv_bn(w, 2 * w, 3, 2)  # 96
        self.e3 = conv_bn(2 * w, 2 * w, 3, 2)  # 48
        self.d2 = conv_bn(4 * w, 2 * w, 3)
        self.d1 = conv_bn(3 * w, w, 3)
        self.out = nn.Conv2d(w, cout, 1)

    def forward(self, x):
        e1 = self.e1(x)
        e2 = self.e2(e1)
        e3 = self.e3(e2)
        d2 = self.d2(torch.cat([F.interpolate(e3, scale_factor=2.0, mode="nearest"), e2], 1))
        d1 = self.d1(torch.cat([F.interpolate(d2, scale_factor=2.0, mode="nearest"), e1], 1))
        return self.out(d1)


class MonoBevWaypoint(nn.Module):
    """mono_bev_waypoint, monoVLN Sec. 3.4: the field's BEV features (B,256,192,192) reduced by a
    1x1 conv, a first U-Net completing the features of unobserved cells, a second predicting the
    waypoint heatmap logits (B,192,192)."""
    input_names = ("bev_features",)

    def __init__(self, width=16):
        super().__init__()
        self.reduce = conv_bn(256, width, 1, 1, 0)
        self.complete = UNet(width, width, width)
        self.heat = UNet(width, width, 1)

    def forward(self, bev_features):
        x = self.reduce(bev_features)
        x = F.relu(x + self.complete(x))
        return self.heat(x).squeeze(1)


class MonoViewEncoder(nn.Module):
    """mono_view_encoder, monoVLN Sec. 3.5 (implicit partial completion): an MAE-style ViT over
    the rendered panorama feature map (N,256,32,32): 4 x 4 patches (a stride-4 conv) give 8 x 8
    tokens, tokens with token_mask 1 set to zero (unobserved, or MAE's random masking), position
    embeddings, a [CLS] token, pre-LN layers, LayerNorm; the [CLS] token through a Linear to
    CLIP's 512 (the features IPC aligns to CLIP's image features)."""
    input_names = ("feature_map", "token_mask")

    def __init__(self, width=64, layers=2, heads=4, ff=128, out=512):
        super().__init__()
        self.patch = nn.Conv2d(256, width, 4, 4)
        self.pos = nn.Parameter(torch.randn(1, 64, width) * 0.02)
        self.cls = nn.Parameter(torch.randn(1, 1, width) * 0.02)
        self.blocks = nn.ModuleList([Block(width, heads, ff, 0.0, pre_ln=True) for _ in range(layers)])
        self.ln = nn.LayerNorm(width)
        self.proj = nn.Linear(width, out)

    def forward(self, feature_map, token_mask):
        t = self.patch(feature_map).flatten(2).transpose(1, 2)  # (N,64,w), token k = patch (k / 8, k % 8)
        t = t * (1.0 - token_mask).unsqueeze(-1) + self.pos
        x = torch.cat([self.cls.expand(t.shape[0], -1, -1), t], 1)
        for b in self.blocks:
            x = b(x)
        return self.proj(self.ln(x)[:, 0])


# -------------------------------------------------------------------------------------------
# The model set: file stems, contracts, variants, architectures
# -------------------------------------------------------------------------------------------
def tokenizer_json(kind):
    """The synthetic tokenizer.json build_models.py writes (its own code), and its info."""
    import build_models as B
    return B.TOKENIZERS[kind]()


_VOCAB = {}


def vocab_size(kind):
    if kind not in _VOCAB:
        _VOCAB[kind] = tokenizer_json(kind)[1]["vocab_size"]
    return _VOCAB[kind]


# stem: (contract, variant, class, tokenizer kind, default arch). The widths keep the whole
# exported tree (models/trained, 37 distinct files, float16 weights) under ~15 MB: see
# docs/training.md "Size".
_T64 = dict(width=64, layers=2, heads=4, ff=128)
STEMS = {
    "clip_image": ("clip_image", "default", ClipImage, None, dict(widths=[16, 32, 64, 96])),
    "clip_text": ("clip_text", "default", ClipText, "clip", dict(width=96, layers=2, heads=4, ff=192)),
    "dinov2": ("dinov2", "default", DinoV2, None, dict(stem=[16, 32], width=64, layers=2, heads=4, ff=128)),
    "semantic_encoder": ("semantic_encoder", "default", SemanticEncoder, None, dict(widths=[16, 32, 48, 64])),
    "depth_encoder": ("depth_encoder", "default", DepthEncoder, None, dict(widths=[16, 24, 32, 48, 64])),
    "landmark_scorer": ("landmark_scorer", "default", LandmarkScorer, None, dict(rank=128)),
    "waypoint_predictor": ("waypoint_predictor", "default", WaypointPredictor, None, dict(_T64)),
    "fild_waypoint_predictor": ("fild_waypoint_predictor", "default", FildWaypointPredictor, None,
                                dict(width=72, layers=3, heads=12, ff=144, landmark=True)),
    "fild_waypoint_predictor_rgbd": ("fild_waypoint_predictor", "rgbd", FildWaypointPredictor, None,
                                     dict(width=72, layers=3, heads=12, ff=144, landmark=False)),
    "text_encoder": ("text_encoder", "r2r", TextEncoder, "bert", dict(_T64, max_positions=256)),
    "text_encoder_rxr": ("text_encoder", "rxr", TextEncoder, "xlmr", dict(_T64, max_positions=256)),
    "panorama_encoder": ("panorama_encoder", "default", PanoramaEncoder, None, dict(_T64)),
    "planner": ("planner", "default", Planner, None, dict(_T64)),
    "fild_planner": ("fild_planner", "default", Planner, None, dict(_T64, landmark=True)),
    "mvtopo_fusion": ("mvtopo_fusion", "late-max", MvTopoFusion, None, dict(fusion="late", pool="max", width=64)),
    "mvtopo_fusion_late_avg": ("mvtopo_fusion", "late-avg", MvTopoFusion, None, dict(fusion="late", pool="avg", width=64)),
    "mvtopo_fusion_early": ("mvtopo_fusion", "early-max", MvTopoFusion, None, dict(fusion="early", pool="max", width=64)),
    "mvtopo_fusion_none": ("mvtopo_fusion", "none", MvTopoFusion, None, dict(fusion="none", pool="max", width=64)),
    "mvtopo_panorama_encoder": ("mvtopo_panorama_encoder", "default", MvTopoPanoramaEncoder, None, dict(_T64)),
    # UNTRAINED: defined and export-checked, in no training set and not in models/trained
    "lseg_image": ("lseg_image", "default", LsegImage, None, dict(_T64, patch=16, head=32, ups=2)),
    "ovl_waypoint": ("ovl_waypoint", "default", OvlWaypoint, None, dict(width=64, heads=4, ff=128, proj=64, state=96)),
    "pointgoal_policy": ("pointgoal_policy", "default", PointGoalPolicy, None, dict(ch=[16, 32, 16], feat=128, emb=16, state=128)),
    "ovl_velocity": ("ovl_velocity", "default", OvlVelocity, None, dict(proj=64, emb=16, state=96)),
    "mobilesam_image": ("mobilesam_image", "default", MobileSamImage, None,
                        dict(ch=[16, 32, 64], mbconv=1, blocks=1, heads=4, ff=128, neck=256)),
    "mono_bev_waypoint": ("mono_bev_waypoint", "default", MonoBevWaypoint, None, dict(width=16)),
    "mono_view_encoder": ("mono_view_encoder", "ipc", MonoViewEncoder, None, dict(_T64)),
}

# Widths for the seconds-long smoke run (same code paths, same contracts).
_T16 = dict(width=16, layers=1, heads=2, ff=32)
TINY = {
    "clip_image": dict(widths=[8, 8, 16, 16]),
    "clip_text": dict(_T16),
    "dinov2": dict(stem=[8, 16], **_T16),
    "semantic_encoder": dict(widths=[8, 8, 16, 16]),
    "depth_encoder": dict(widths=[4, 8, 8, 16, 16]),
    "landmark_scorer": dict(rank=16),
    "waypoint_predictor": dict(_T16),
    "fild_waypoint_predictor": dict(width=24, layers=1, heads=12, ff=32, landmark=True),
    "fild_waypoint_predictor_rgbd": dict(width=24, layers=1, heads=12, ff=32, landmark=False),
    "text_encoder": dict(_T16),
    "text_encoder_rxr": dict(_T16),
    "panorama_encoder": dict(_T16),
    "planner": dict(_T16),
    "fild_planner": dict(_T16, landmark=True),
    "mvtopo_fusion": dict(fusion="late", pool="max", width=16),
    "mvtopo_fusion_late_avg": dict(fusion="late", pool="avg", width=16),
    "mvtopo_fusion_early": dict(fusion="early", pool="max", width=16),
    "mvtopo_fusion_none": dict(fusion="none", pool="max", width=16),
    "mvtopo_panorama_encoder": dict(_T16),
    "lseg_image": dict(_T16, head=8, ups=1),
    "ovl_waypoint": dict(width=16, heads=2, ff=32, proj=16, state=16),
    "pointgoal_policy": dict(ch=[4, 4, 2], feat=16, emb=8, state=16),
    "ovl_velocity": dict(proj=16, emb=8, state=16),
    "mobilesam_image": dict(ch=[4, 8, 16], heads=2, ff=32),
    "mono_bev_waypoint": dict(width=4),
    "mono_view_encoder": dict(_T16),
}

MVTOPO_FUSIONS = ["mvtopo_fusion", "mvtopo_fusion_late_avg", "mvtopo_fusion_early", "mvtopo_fusion_none"]
SHARED = ["clip_image", "clip_text", "dinov2", "semantic_encoder", "depth_encoder", "landmark_scorer"]
TOKENIZER_STEMS = ["clip_text", "text_encoder", "text_encoder_rxr"]  # <stem>.tokenizer.json beside each
# Stems with a definition and an export check (scripts/check_exports.py exports random-init
# checkpoints of them) but no training stage: OVL-MAP's four and monoVLN's three modules. They
# are in no set of SETS and no folder of FOLDERS (so not in models/trained); the exporter reads
# them from <ckpt>/untrained/<stem>.pt when present and writes them to OUT/untrained/ with
# vln.size = checkpoint (not trained). mono_view_encoder_plain is the same contract (not here).
UNTRAINED = ["lseg_image", "ovl_waypoint", "pointgoal_policy", "ovl_velocity", "mobilesam_image", "mono_bev_waypoint",
             "mono_view_encoder"]
UNTRAINED_SET = "untrained"  # the checkpoint folder and the exported folder of UNTRAINED

# -------------------------------------------------------------------------------------------
# Training units ("sets": each trained once, checkpoints in <ckpt>/<set>/<stem>.pt) and the
# exported tree (models/trained/<folder>/, one folder per agent variant of docs/training.md)
# -------------------------------------------------------------------------------------------
# The planner sets: every one trained end to end from the same step shards, batches, budget
# and seed. set: (the set's stems, MV-Topo fusion stem or None)
PLANNER_SETS = {
    "etpnav": ["text_encoder", "text_encoder_rxr", "panorama_encoder", "planner"],
    "fild": ["text_encoder", "text_encoder_rxr", "panorama_encoder", "fild_planner"],
    "mv-topo": ["text_encoder", "text_encoder_rxr", "mvtopo_fusion", "mvtopo_panorama_encoder", "planner"],
    "mv-topo-late-avg": ["text_encoder", "text_encoder_rxr", "mvtopo_fusion_late_avg", "mvtopo_panorama_encoder", "planner"],
    "mv-topo-early": ["text_encoder", "text_encoder_rxr", "mvtopo_fusion_early", "mvtopo_panorama_encoder", "planner"],
    "mv-topo-none": ["text_encoder", "text_encoder_rxr", "mvtopo_fusion_none", "mvtopo_panorama_encoder", "planner"],
}
SETS = {
    "shared": list(SHARED),
    "etpnav": ["waypoint_predictor"] + PLANNER_SETS["etpnav"],
    "fild": ["fild_waypoint_predictor", "fild_waypoint_predictor_rgbd"] + PLANNER_SETS["fild"],
    **{k: v for k, v in PLANNER_SETS.items() if k.startswith("mv-topo")},
}
# the stage that trains each (set, stem)
STAGE_OF = {**{("shared", s): "encoders" for s in SHARED}, ("etpnav", "waypoint_predictor"): "waypoints",
            ("fild", "fild_waypoint_predictor"): "fild_waypoints", ("fild", "fild_waypoint_predictor_rgbd"): "fild_waypoints",
            **{(k, s): "planner" for k, v in PLANNER_SETS.items() for s in v}}


def _folder(*parts):
    out = {}
    for p in parts:
        out.update(p)
    return out


_ETP_PLANNER = {s: "etpnav" for s in PLANNER_SETS["etpnav"]}
_FILD_PLANNER = {s: "fild" for s in PLANNER_SETS["fild"]}
_SH = lambda *stems: {s: "shared" for s in stems}  # noqa: E731

# folder: {stem: the set its file comes from}. Exactly the files the folder's agent variant
# loads (src/agents: the ETPNav backbone loads waypoint_predictor, panorama_encoder, planner and
# the text encoders before FILD-Nav / MV-Topo replace some of its stages, so those are there
# too: ETPNav's files, loaded and unused), except etpnav/, which also holds every shared encoder
# (vln train-data steps records all view features with it).
FOLDERS = {
    "shared": _SH(*SHARED),
    "etpnav": _folder(_SH(*SHARED), {"waypoint_predictor": "etpnav"}, _ETP_PLANNER),
    # FILD-Nav Table 2: landmarks.waypoint x landmarks.node
    "fild-nav": _folder(_SH("clip_image", "clip_text", "dinov2", "depth_encoder", "landmark_scorer"),
                        {"waypoint_predictor": "etpnav", "planner": "etpnav", "fild_waypoint_predictor": "fild"},
                        _FILD_PLANNER),
    "fild-nav-waypoint": _folder(_SH("clip_image", "clip_text", "dinov2", "depth_encoder", "landmark_scorer"),
                                 {"waypoint_predictor": "etpnav", "fild_waypoint_predictor": "fild"}, _ETP_PLANNER),
    "fild-nav-node": _folder(_SH("clip_image", "clip_text", "dinov2", "depth_encoder", "landmark_scorer"),
                             {"waypoint_predictor": "etpnav", "planner": "etpnav", "fild_waypoint_predictor_rgbd": "fild"},
                             _FILD_PLANNER),
    "fild-nav-none": _folder(_SH("clip_image", "dinov2", "depth_encoder"),
                             {"waypoint_predictor": "etpnav", "fild_waypoint_predictor_rgbd": "fild"}, _ETP_PLANNER),
    # MV-Topo Tables II / III
    **{k: _folder(_SH("clip_image", "depth_encoder", *(() if k == "mv-topo-none" else ("semantic_encoder",))),
                  {"waypoint_predictor": "etpnav", "panorama_encoder": "etpnav"}, {s: k for s in PLANNER_SETS[k]})
       for k in ("mv-topo", "mv-topo-late-avg", "mv-topo-early", "mv-topo-none")},
}
# files a folder holds beyond what its agent loads: etpnav/ is also the model folder of `vln
# train-data steps`, which records every encoder's view features and FILD-Nav's waypoint inputs
FOLDER_EXTRA = {"etpnav": ["clip_text", "dinov2", "landmark_scorer", "semantic_encoder"]}
# each folder's agent and options (what `vln models check --config` builds on it)
FOLDER_AGENTS = {
    "etpnav": ("etpnav", {}),
    "fild-nav": ("fild-nav", {"landmarks": {"waypoint": True, "node": True}}),
    "fild-nav-waypoint": ("fild-nav", {"landmarks": {"waypoint": True, "node": False}}),
    "fild-nav-node": ("fild-nav", {"landmarks": {"waypoint": False, "node": True}}),
    "fild-nav-none": ("fild-nav", {"landmarks": {"waypoint": False, "node": False}}),
    "mv-topo": ("mv-topo", {"fusion": "late", "semantic_pool": "max"}),
    "mv-topo-late-avg": ("mv-topo", {"fusion": "late", "semantic_pool": "avg"}),
    "mv-topo-early": ("mv-topo", {"fusion": "early", "semantic_pool": "max"}),
    "mv-topo-none": ("mv-topo", {"fusion": "none"}),
}


def file_homes():
    """(set, stem) -> the folder holding the real file: the first folder (in FOLDERS order)
    that has it; every other folder with that file links to it."""
    homes = {}
    for folder, files in FOLDERS.items():
        for stem, src in files.items():
            homes.setdefault((src, stem), folder)
    return homes


def arch_for(stem, preset="default"):
    contract, variant, cls, tok, arch = STEMS[stem]
    a = dict(arch)
    if preset == "tiny":
        a.update(TINY.get(stem, {}))
    elif preset != "default":
        raise ValueError(f"unknown architecture preset {preset!r}")
    if tok:
        a["vocab"] = vocab_size(tok)
    return a


def build(stem, arch=None):
    if stem not in STEMS:
        raise KeyError(f"{stem}: not a vln model file (known: {', '.join(STEMS)})")
    cls = STEMS[stem][2]
    return cls(**(arch if arch is not None else arch_for(stem)))


def parameters(module):
    return sum(p.numel() for p in module.parameters())


def save_ckpt(path, stem, arch, module, meta=None, heads=None):
    contract, variant, _, tok, _ = STEMS[stem]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ck = {"format": CKPT_FORMAT, "stem": stem, "contract": contract, "variant": variant, "tokenizer": tok or "",
          "arch": json.dumps(arch, sort_keys=True), "meta": json.dumps(meta or {}, sort_keys=True),
          "state_dict": {k: v.detach().cpu().clone() for k, v in module.state_dict().items()}}
    if heads is not None:
        ck["train_heads"] = {k: v.detach().cpu().clone() for k, v in heads.state_dict().items()}
    tmp = path.with_name(path.name + ".partial")
    torch.save(ck, str(tmp))
    tmp.replace(path)


def read_ckpt(path):
    """The checkpoint dict (weights_only: plain tensors and strings)."""
    ck = torch.load(str(path), map_location="cpu", weights_only=True)
    if not isinstance(ck, dict) or ck.get("format") != CKPT_FORMAT:
        raise ValueError(f"{path}: not a {CKPT_FORMAT} checkpoint (format {ck.get('format') if isinstance(ck, dict) else type(ck)})")
    ck["arch"] = json.loads(ck["arch"])
    ck["meta"] = json.loads(ck["meta"])
    return ck


def load_ckpt(path, strict=True):
    """(module, checkpoint dict) from a checkpoint, loaded strictly."""
    ck = read_ckpt(path)
    m = build(ck["stem"], ck["arch"])
    m.load_state_dict(ck["state_dict"], strict=strict)
    return m, ck
