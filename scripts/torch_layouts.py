"""PyTorch definitions of the published checkpoint layouts that export_checkpoints.py reads.

Each class below is written for this project (no code is taken from the original repositories);
its `state_dict()` has exactly the key names and shapes of the published checkpoint part it
stands for, so that a real checkpoint loads into it with the strict check of `load_strict`:

  DdppoDepthEncoder      habitat-baselines v0.1.7 DD-PPO `ResNetEncoder` (ResNet-50, base 32,
                         GroupNorm 16, compression to 128 x 4 x 4), as VLN-CE's
                         `VlnResnetDepthEncoder.visual_encoder` loads it from
                         `gibson-2plus-resnet50.pth` (`actor_critic.net.visual_encoder.*`) and as
                         ETPNav keeps it in its checkpoints (`net.depth_encoder.visual_encoder.*`)
  EtpVlnBert             ETPNav's `GlocalTextPathNavCMT` (vilmodel_cmt.py, the global-only model
                         ETPNav trains in VLN-CE) under `net.vln_bert.*` / `net.module.vln_bert.*`:
                         embeddings + 9 language layers, panorama embedding + 2 pre-norm layers,
                         global map encoder with 4 graph-aware cross-modal layers, global SAP head
  TrmWaypointPredictor   ETPNav's `BinaryDistPredictor_TRM` (waypoint_pred/TRM_net.py), the state
                         dict under `['predictor']['state_dict']` of `check_cwp_bestdist_hfov*`
  OpenAIClip             the `clip` package's ViT-B/32 (OpenAI's ViT-B-32.pt, ETPNav's
                         net.rgb_encoder.model.*), converted to transformers' CLIPModel keys
  clip_config / bert_config  transformers' CLIPModel (ViT-B/32) and BertModel configs

Facts used (from the published code): key names, shapes, the masks (-10000 additive),
LayerNorm epsilons (BERT-style 1e-12, the pano encoder's torch defaults 1e-5 inside the layers),
erf GELU, the waypoint predictor's +-1 neighbour attention mask.
"""
import math
import pickle
import sys
import types
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn


class LayoutError(Exception):
    """A checkpoint whose keys or shapes are not the expected layout."""


# -------------------------------------------------------------------------------------------
# Loading
# -------------------------------------------------------------------------------------------
class _Missing(dict):
    """Stands in for a pickled class whose module is not installed (habitat's Config, yacs'
    CfgNode in ETPNav and DD-PPO checkpoints): keeps its items and state, never its behaviour."""

    def __setstate__(self, state):
        self.__dict__["_state"] = state


class _TolerantUnpickler(pickle.Unpickler):
    def find_class(self, module, name):
        try:
            return super().find_class(module, name)
        except (ImportError, AttributeError):
            return type(name, (_Missing,), {"__module__": "missing." + module})


_tolerant = types.ModuleType("vln_tolerant_pickle")
_tolerant.Unpickler = _TolerantUnpickler
_tolerant.load = pickle.load
_tolerant.loads = pickle.loads
_tolerant.dump = pickle.dump
_tolerant.dumps = pickle.dumps
_tolerant.__name__ = "vln_tolerant_pickle"


def torch_load(path):
    """torch.load of a training checkpoint on CPU. Training checkpoints pickle config objects
    (habitat/yacs), so weights_only=True refuses them; classes whose modules are not installed
    are replaced by plain dicts instead of failing the load. Only load files you trust."""
    path = Path(path)
    if not path.is_file():
        raise LayoutError(f"{path}: no such checkpoint file")
    try:
        return torch.load(str(path), map_location="cpu", weights_only=True)
    except Exception:  # noqa: BLE001 - fall back to the full unpickler below
        pass
    return torch.load(str(path), map_location="cpu", weights_only=False, pickle_module=_tolerant)


def _fmt_shape(s):
    return "(" + ", ".join(str(int(d)) for d in s) + ("," if len(s) == 1 else "") + ")"


def _listing(title, rows, limit=25):
    out = [f"  {title} ({len(rows)}):"]
    out += [f"    {r}" for r in rows[:limit]]
    if len(rows) > limit:
        out.append(f"    ... and {len(rows) - limit} more")
    return out


def check_state(expected, state, source, layout, ignored=()):
    """Compare a state dict with the expected {key: shape}; raise LayoutError listing every
    missing, unexpected and mis-shaped key. `ignored`: predicates for keys that are known parts
    of the file but not of this export (heads, buffers); they are neither loaded nor reported."""
    missing = sorted(k for k in expected if k not in state)
    unexpected = sorted(k for k in state if k not in expected and not any(f(k) for f in ignored))
    misshaped = sorted(k for k in expected if k in state and tuple(state[k].shape) != tuple(expected[k]))
    if not (missing or unexpected or misshaped):
        return
    lines = [f"{source}: not the {layout} layout:"]
    if missing:
        lines += _listing("missing keys", [f"{k}  expected shape {_fmt_shape(expected[k])}" for k in missing])
    if unexpected:
        lines += _listing("unexpected keys", [f"{k}  shape {_fmt_shape(state[k].shape)}" for k in unexpected])
    if misshaped:
        lines += _listing("mis-shaped keys", [f"{k}  expected shape {_fmt_shape(expected[k])}, got "
                                               f"{_fmt_shape(state[k].shape)}" for k in misshaped])
    lines.append("  nothing was exported (a partial load would give a different network)")
    raise LayoutError("\n".join(lines))


def load_strict(module, state, source, layout, ignored=()):
    """Load `state` into `module` only if it matches module.state_dict() key for key and shape."""
    expected = {k: tuple(v.shape) for k, v in module.state_dict().items()}
    check_state(expected, state, source, layout, ignored)
    module.load_state_dict({k: state[k] for k in expected}, strict=True)
    return module


def sub_state(state, prefix):
    """The keys under `prefix`, with the prefix removed."""
    return {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}


def find_prefix(state, candidates, source, what):
    """The first candidate prefix that some key starts with; a LayoutError naming what the file
    has at its top level otherwise."""
    for p in candidates:
        if any(k.startswith(p) for k in state):
            return p
    tops = sorted({".".join(k.split(".")[:3]) for k in state})[:12]
    raise LayoutError(f"{source}: no {what} weights: none of the keys starts with "
                      f"{' or '.join(repr(c) for c in candidates)} (the file has e.g. {', '.join(tops)})")


def legacy_layernorm_names(state):
    """Old TF-converted BERT checkpoints (bert-base-uncased's own file) name LayerNorm
    parameters gamma/beta; transformers renames them on load, and so do we."""
    out = {}
    for k, v in state.items():
        if k.endswith(".gamma"):
            k = k[:-6] + ".weight"
        elif k.endswith(".beta"):
            k = k[:-5] + ".bias"
        out[k] = v
    return out


# -------------------------------------------------------------------------------------------
# DD-PPO ResNet-50 depth encoder (habitat-baselines v0.1.7 ResNetEncoder)
# -------------------------------------------------------------------------------------------
def _conv(cin, cout, k, stride=1):
    return nn.Conv2d(cin, cout, kernel_size=k, stride=stride, padding=k // 2, bias=False)


class DdppoBottleneck(nn.Module):
    expansion = 4

    def __init__(self, cin, planes, groups, stride=1, downsample=None):
        super().__init__()
        out = planes * self.expansion
        # 1x1, GN, ReLU, 3x3 (stride here), GN, ReLU, 1x1, GN: indices 0..7 as in the checkpoint
        self.convs = nn.Sequential(
            _conv(cin, planes, 1), nn.GroupNorm(groups, planes), nn.ReLU(True),
            _conv(planes, planes, 3, stride), nn.GroupNorm(groups, planes), nn.ReLU(True),
            _conv(planes, out, 1), nn.GroupNorm(groups, out))
        self.downsample = downsample
        self.relu = nn.ReLU(True)

    def forward(self, x):
        skip = x if self.downsample is None else self.downsample(x)
        return self.relu(self.convs(x) + skip)


class DdppoResNet(nn.Module):
    def __init__(self, cin=1, base=32, groups=16, blocks=(3, 4, 6, 3)):
        super().__init__()
        self.conv1 = nn.Sequential(nn.Conv2d(cin, base, 7, 2, 3, bias=False), nn.GroupNorm(groups, base), nn.ReLU(True))
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        c = base
        for i, n in enumerate(blocks):
            planes = base * 2 ** i
            stride = 1 if i == 0 else 2
            layers = []
            for j in range(n):
                down = None
                if j == 0 and (stride != 1 or c != planes * 4):
                    down = nn.Sequential(nn.Conv2d(c, planes * 4, 1, stride, bias=False), nn.GroupNorm(groups, planes * 4))
                layers.append(DdppoBottleneck(c, planes, groups, stride if j == 0 else 1, down))
                c = planes * 4
            setattr(self, f"layer{i + 1}", nn.Sequential(*layers))
        self.final_channels = c

    def forward(self, x):
        x = self.maxpool(self.conv1(x))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))


class DdppoDepthEncoder(nn.Module):
    """ResNetEncoder over a depth-only observation space of 256 x 256 x 1: depth NHWC -> average
    pool 2 -> ResNet-50 -> compression conv 3x3 to round(2048 / 4^2) = 128 channels, GN(1), ReLU.
    normalize_visual_inputs is False for depth (running_mean_and_var is an empty Sequential)."""

    def __init__(self, base=32, groups=16, blocks=(3, 4, 6, 3), size=256):
        super().__init__()
        self.backbone = DdppoResNet(1, base, groups, blocks)
        final = int(size // 2 / 32)
        ch = int(round(2048 / final ** 2))
        self.compression = nn.Sequential(nn.Conv2d(self.backbone.final_channels, ch, 3, padding=1, bias=False),
                                         nn.GroupNorm(1, ch), nn.ReLU(True))

    def forward(self, depth):
        x = F.avg_pool2d(depth.permute(0, 3, 1, 2), 2)
        return self.compression(self.backbone(x))


DDPPO_PREFIXES = ("actor_critic.net.visual_encoder.", "net.module.depth_encoder.visual_encoder.",
                  "net.depth_encoder.visual_encoder.")


# -------------------------------------------------------------------------------------------
# BERT-style blocks (ETPNav's vilmodel_cmt.py and the waypoint predictor's pytorch_transformers)
# -------------------------------------------------------------------------------------------
def gelu(x):
    return x * 0.5 * (1.0 + torch.erf(x / math.sqrt(2.0)))


def neg_mask(mask):
    """(B, L) 1/0 or bool -> (B, 1, 1, L) additive: 0 kept, -10000 masked (ETPNav's extend_neg_masks)."""
    return (1.0 - mask[:, None, None, :].to(torch.float32)) * -10000.0


class Heads(nn.Module):
    """query/key/value projections and scaled dot-product attention with an additive mask."""

    def __init__(self, width, heads, ctx_width=None):
        super().__init__()
        self.heads, self.dh = heads, width // heads
        self.query = nn.Linear(width, width)
        self.key = nn.Linear(ctx_width or width, width)
        self.value = nn.Linear(ctx_width or width, width)

    def split(self, x):
        b, n, _ = x.shape
        return x.view(b, n, self.heads, self.dh).permute(0, 2, 1, 3)

    def forward(self, x, ctx, add_mask):
        q, k, v = self.split(self.query(x)), self.split(self.key(ctx)), self.split(self.value(ctx))
        s = torch.matmul(q, k.transpose(-1, -2)) / math.sqrt(self.dh) + add_mask
        o = torch.matmul(torch.softmax(s, -1), v).permute(0, 2, 1, 3)
        return o.reshape(o.shape[0], o.shape[1], self.heads * self.dh)


class AddNorm(nn.Module):
    """dense, residual, LayerNorm (BertSelfOutput / BertOutput)."""

    def __init__(self, cin, width, eps):
        super().__init__()
        self.dense = nn.Linear(cin, width)
        self.LayerNorm = nn.LayerNorm(width, eps=eps)

    def forward(self, h, residual):
        return self.LayerNorm(self.dense(h) + residual)


class SelfAttention(nn.Module):
    """BertAttention: `self` (query/key/value) and `output` (dense/LayerNorm)."""

    def __init__(self, width, heads, eps):
        super().__init__()
        self.self = Heads(width, heads)
        self.output = AddNorm(width, width, eps)

    def forward(self, x, add_mask):
        return self.output(self.self(x, x, add_mask), x)


class CrossAttention(nn.Module):
    """BertXAttention: `att` (query over x, key/value over the context) and `output`."""

    def __init__(self, width, heads, eps):
        super().__init__()
        self.att = Heads(width, heads)
        self.output = AddNorm(width, width, eps)

    def forward(self, x, ctx, add_mask):
        return self.output(self.att(x, ctx, add_mask), x)


class Dense(nn.Module):
    """BertIntermediate: dense + GELU."""

    def __init__(self, width, ff):
        super().__init__()
        self.dense = nn.Linear(width, ff)

    def forward(self, x):
        return gelu(self.dense(x))


class BertBlock(nn.Module):
    """BertLayer: attention, intermediate, output (post-LN)."""

    def __init__(self, width, heads, ff, eps):
        super().__init__()
        self.attention = SelfAttention(width, heads, eps)
        self.intermediate = Dense(width, ff)
        self.output = AddNorm(ff, width, eps)

    def forward(self, x, add_mask):
        a = self.attention(x, add_mask)
        return self.output(self.intermediate(a), a)


# -------------------------------------------------------------------------------------------
# ETPNav GlocalTextPathNavCMT (global branch only, as trained in VLN-CE)
# -------------------------------------------------------------------------------------------
class EtpConfig:
    """ETPNav's vlnbert_init.get_vlnbert_models(): the BERT config file's sizes plus its fixed
    choices (image 512, depth 128, angle 4, 100 steps, 9 / 2 / 4 layers, depth embedding and
    graph spatial relations on)."""

    def __init__(self, bert_json, num_l_layers=9, num_pano_layers=2, num_x_layers=4, rxr=False):
        c = bert_json
        self.vocab_size = c["vocab_size"]
        self.hidden_size = c["hidden_size"]
        self.heads = c["num_attention_heads"]
        self.ff = c["intermediate_size"]
        self.max_positions = c["max_position_embeddings"]
        self.type_vocab_size = 2 if rxr else c.get("type_vocab_size", 2)
        self.eps = c.get("layer_norm_eps", 1e-12)
        act = c.get("hidden_act", "gelu")
        if act != "gelu":
            raise LayoutError(f"ETPNav config: hidden_act {act!r} (only ETPNav's erf gelu is written here)")
        self.num_l_layers, self.num_pano_layers, self.num_x_layers = num_l_layers, num_pano_layers, num_x_layers
        self.image_feat_size, self.depth_feat_size, self.angle_feat_size = 512, 128, 4
        self.max_action_steps = 100


class EtpEmbeddings(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.word_embeddings = nn.Embedding(c.vocab_size, c.hidden_size, padding_idx=0)
        self.position_embeddings = nn.Embedding(c.max_positions, c.hidden_size)
        self.token_type_embeddings = nn.Embedding(c.type_vocab_size, c.hidden_size)
        self.LayerNorm = nn.LayerNorm(c.hidden_size, eps=c.eps)

    def forward(self, ids):
        pos = torch.arange(ids.shape[1], device=ids.device)[None, :]
        e = self.word_embeddings(ids) + self.position_embeddings(pos) + self.token_type_embeddings(torch.zeros_like(ids))
        return self.LayerNorm(e)


class EtpLanguageEncoder(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.layer = nn.ModuleList([BertBlock(c.hidden_size, c.heads, c.ff, c.eps) for _ in range(c.num_l_layers)])

    def forward(self, x, mask):
        m = neg_mask(mask)
        for blk in self.layer:
            x = blk(x, m)
        return x


class PackedAttention(nn.Module):
    """The parameters of torch's nn.MultiheadAttention (in_proj_weight / in_proj_bias packing
    q, k, v; out_proj), with the computation written out: nn.MultiheadAttention's own forward
    traces with the batch and sequence sizes baked into its reshapes, so its export only runs at
    the tracing size."""

    def __init__(self, width, heads):
        super().__init__()
        self.heads, self.dh = heads, width // heads
        self.in_proj_weight = nn.Parameter(torch.empty(3 * width, width))
        self.in_proj_bias = nn.Parameter(torch.zeros(3 * width))
        self.out_proj = nn.Linear(width, width)
        nn.init.xavier_uniform_(self.in_proj_weight)

    def forward(self, x, pad=None, add_mask=None):  # x: (B, L, D), pad: (B, L) True = padding key
        b, n, d = x.shape
        q, k, v = F.linear(x, self.in_proj_weight, self.in_proj_bias).chunk(3, dim=-1)  # q, k, v order
        split = lambda t: t.reshape(b, n, self.heads, self.dh).transpose(1, 2)  # noqa: E731
        s = torch.matmul(split(q), split(k).transpose(-1, -2)) / math.sqrt(self.dh)
        if pad is not None:
            s = s.masked_fill(pad[:, None, None, :], float("-inf"))
        if add_mask is not None:
            s = s + add_mask
        o = torch.matmul(torch.softmax(s, -1), split(v)).transpose(1, 2).reshape(b, n, d)
        return self.out_proj(o)


class PreNormLayer(nn.Module):
    """ETPNav's TransformerEncoderLayer with normalize_before=True (multi-head attention with
    nn.MultiheadAttention's parameters, torch LayerNorm defaults, erf GELU)."""

    def __init__(self, width, heads, ff):
        super().__init__()
        self.self_attn = PackedAttention(width, heads)
        self.linear1 = nn.Linear(width, ff)
        self.linear2 = nn.Linear(ff, width)
        self.norm1 = nn.LayerNorm(width)
        self.norm2 = nn.LayerNorm(width)

    def forward(self, x, pad):  # x: (B, L, D), pad: (B, L) True = padding
        x = x + self.self_attn(self.norm1(x), pad)
        return x + self.linear2(F.gelu(self.linear1(self.norm2(x))))


class PanoEncoder(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.layers = nn.ModuleList([PreNormLayer(c.hidden_size, c.heads, c.ff) for _ in range(c.num_pano_layers)])
        self.norm = nn.LayerNorm(c.hidden_size, eps=1e-12)

    def forward(self, x, pad):
        for lyr in self.layers:
            x = lyr(x, pad)
        return self.norm(x)


class EtpImageEmbeddings(nn.Module):
    def __init__(self, c):
        super().__init__()
        h = c.hidden_size
        self.img_linear = nn.Linear(c.image_feat_size, h)
        self.img_layer_norm = nn.LayerNorm(h, eps=1e-12)
        self.loc_linear = nn.Linear(c.angle_feat_size, h)
        self.loc_layer_norm = nn.LayerNorm(h, eps=1e-12)
        self.dep_linear = nn.Linear(c.depth_feat_size, h)
        self.dep_layer_norm = nn.LayerNorm(h, eps=1e-12)
        self.nav_type_embedding = nn.Embedding(2, h)  # ETPNav: 0 non-candidate / padding, 1 candidate
        self.layer_norm = nn.LayerNorm(h, eps=1e-12)
        self.pano_encoder = PanoEncoder(c)


class GraphXLayer(nn.Module):
    """GraphLXRTXLayer without the language branch (use_lang2visn_attn = False)."""

    def __init__(self, c):
        super().__init__()
        h = c.hidden_size
        self.visn_self_att = SelfAttention(h, c.heads, c.eps)
        self.visn_inter = Dense(h, c.ff)
        self.visn_output = AddNorm(c.ff, h, c.eps)
        self.visual_attention = CrossAttention(h, c.heads, c.eps)

    def forward(self, txt, txt_mask, x, x_mask):
        x = self.visual_attention(x, txt, txt_mask)
        x = self.visn_self_att(x, x_mask)
        return self.visn_output(self.visn_inter(x), x)


class CrossmodalEncoder(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.x_layers = nn.ModuleList([GraphXLayer(c) for _ in range(c.num_x_layers)])


class GlobalMapEncoder(nn.Module):
    def __init__(self, c):
        super().__init__()
        h = c.hidden_size
        self.gmap_pos_embeddings = nn.Sequential(nn.Linear(c.angle_feat_size + 3, h), nn.LayerNorm(h, eps=1e-12))
        self.gmap_step_embeddings = nn.Embedding(c.max_action_steps, h)
        self.encoder = CrossmodalEncoder(c)
        self.sprel_linear = nn.Linear(1, 1)


class SapHead(nn.Module):
    def __init__(self, h):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(h, h), nn.ReLU(), nn.LayerNorm(h, eps=1e-12), nn.Dropout(0.1), nn.Linear(h, 1))

    def forward(self, x):
        return self.net(x)


class EtpVlnBert(nn.Module):
    """ETPNav's `vln_bert` (GlocalTextPathNavCMT): every parameter of the checkpoint's
    `net.vln_bert.*` keys, with the three computations the contracts need."""

    def __init__(self, c):
        super().__init__()
        self.config = c
        self.embeddings = EtpEmbeddings(c)
        self.lang_encoder = EtpLanguageEncoder(c)
        self.img_embeddings = EtpImageEmbeddings(c)
        self.global_encoder = GlobalMapEncoder(c)
        self.global_sap_head = SapHead(c.hidden_size)

    def forward_text(self, ids, mask):
        return self.lang_encoder(self.embeddings(ids), mask)

    def forward_panorama(self, rgb, depth, loc, nav_types, lengths):
        """ETPNav forward_panorama; nav_types in ETPNav's coding (1 candidate, 0 otherwise)."""
        ie = self.img_embeddings
        x = ie.img_layer_norm(ie.img_linear(rgb)) + ie.dep_layer_norm(ie.dep_linear(depth))
        x = x + ie.loc_layer_norm(ie.loc_linear(loc)) + ie.nav_type_embedding(nav_types)
        x = x + self.embeddings.token_type_embeddings.weight[1]  # token type 1 for visual tokens
        x = ie.layer_norm(x)
        L = rgb.shape[1]
        pad = torch.arange(L, device=rgb.device)[None, :] >= lengths[:, None]
        return ie.pano_encoder(x, pad)

    def forward_global_logits(self, txt_embeds, txt_masks, step_ids, img_fts, pos_fts, gmap_masks, pair_dists):
        """ETPNav forward_navigation's global branch up to the pre-mask logits."""
        g = self.global_encoder
        x = img_fts + g.gmap_step_embeddings(step_ids) + g.gmap_pos_embeddings(pos_fts)
        sprels = g.sprel_linear(pair_dists.unsqueeze(3)).squeeze(3).unsqueeze(1)  # (B,1,N,N)
        tm, xm = neg_mask(txt_masks), neg_mask(gmap_masks) + sprels
        for lyr in g.encoder.x_layers:
            x = lyr(txt_embeds, tm, x, xm)
        return self.global_sap_head(x).squeeze(2)


ETP_PREFIXES = ("net.module.vln_bert.", "net.vln_bert.", "module.vln_bert.", "vln_bert.")


# -------------------------------------------------------------------------------------------
# ETPNav waypoint predictor (BinaryDistPredictor_TRM)
# -------------------------------------------------------------------------------------------
class TrmEncoder(nn.Module):
    def __init__(self, layers, width, heads, ff):
        super().__init__()
        self.layer = nn.ModuleList([BertBlock(width, heads, ff, 1e-12) for _ in range(layers)])


class TrmBert(nn.Module):
    def __init__(self, layers, width, heads, ff):
        super().__init__()
        self.encoder = TrmEncoder(layers, width, heads, ff)


class TrmWaypointBert(nn.Module):
    def __init__(self, layers, width, heads, ff):
        super().__init__()
        self.bert = TrmBert(layers, width, heads, ff)


def neighbour_mask(n=12, k=1):
    """1 where view j is within k views of view i (circularly): waypoint_pred/utils.get_attention_mask."""
    i = torch.arange(n)
    d = (i[:, None] - i[None, :]).abs()
    return (torch.minimum(d, n - d) <= k).to(torch.float32)


class TrmWaypointPredictor(nn.Module):
    """BinaryDistPredictor_TRM(hidden_dim=768, n_classes=12): depth features of 12 views ->
    per-view Linear(2048, 768) + ReLU -> 2 BERT layers with +-1 neighbour attention ->
    Linear, ReLU, Linear(768, 120) -> (B, 120, 12). `visual_merge` and `mergefeats_LayerNorm`
    are in the checkpoint but unused by ETPNav's forward (its RGB branch is commented out)."""

    def __init__(self, hidden=768, layers=2, heads=12, ff=3072, n_classes=12):
        super().__init__()
        self.visual_fc_depth = nn.Sequential(nn.Flatten(), nn.Linear(128 * 4 * 4, hidden), nn.ReLU(True))
        self.visual_merge = nn.Sequential(nn.Linear(hidden * 2, hidden), nn.ReLU(True))
        self.waypoint_TRM = TrmWaypointBert(layers, hidden, heads, ff)
        self.mergefeats_LayerNorm = nn.LayerNorm(hidden, eps=1e-12)
        self.vis_classifier = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, n_classes * 10))
        self.register_buffer("attn_mask", (1.0 - neighbour_mask()) * -10000.0, persistent=False)

    def forward(self, depth_features):
        """(B, 12, 128, 4, 4) -> (B, 120, 12), rows view*10 + angle bin: ETPNav's logits before
        its final roll by HEATMAP_OFFSET = 5 rows (vln's pipeline does that roll)."""
        b = depth_features.shape[0]
        x = self.visual_fc_depth(depth_features.reshape(b * 12, 128, 4, 4)).reshape(b, 12, -1)
        for blk in self.waypoint_TRM.bert.encoder.layer:
            x = blk(x, self.attn_mask)
        return self.vis_classifier(x).reshape(b, 120, 12)


# -------------------------------------------------------------------------------------------
# OpenAI CLIP ViT-B/32 (the `clip` package's state dict: ViT-B-32.pt, ETPNav's net.rgb_encoder.model.*)
# -------------------------------------------------------------------------------------------
def quick_gelu(x):
    return x * torch.sigmoid(1.702 * x)


class OpenAIResBlock(nn.Module):
    def __init__(self, width, heads):
        super().__init__()
        self.attn = PackedAttention(width, heads)
        self.ln_1 = nn.LayerNorm(width)
        self.mlp = nn.Sequential()
        self.mlp.add_module("c_fc", nn.Linear(width, width * 4))
        self.mlp.add_module("c_proj", nn.Linear(width * 4, width))
        self.ln_2 = nn.LayerNorm(width)

    def forward(self, x, add_mask=None):
        x = x + self.attn(self.ln_1(x), add_mask=add_mask)
        return x + self.mlp.c_proj(quick_gelu(self.mlp.c_fc(self.ln_2(x))))


class OpenAITransformer(nn.Module):
    def __init__(self, width, layers, heads):
        super().__init__()
        self.resblocks = nn.ModuleList([OpenAIResBlock(width, heads) for _ in range(layers)])


class OpenAIVisual(nn.Module):
    def __init__(self, width=768, layers=12, heads=12, patch=32, size=224, out=512):
        super().__init__()
        self.conv1 = nn.Conv2d(3, width, patch, patch, bias=False)
        self.class_embedding = nn.Parameter(torch.randn(width) * width ** -0.5)
        self.positional_embedding = nn.Parameter(torch.randn((size // patch) ** 2 + 1, width) * width ** -0.5)
        self.ln_pre = nn.LayerNorm(width)
        self.transformer = OpenAITransformer(width, layers, heads)
        self.ln_post = nn.LayerNorm(width)
        self.proj = nn.Parameter(torch.randn(width, out) * width ** -0.5)

    def forward(self, x):
        x = self.conv1(x).flatten(2).transpose(1, 2)
        cls = self.class_embedding.expand(x.shape[0], 1, -1)
        x = self.ln_pre(torch.cat([cls, x], 1) + self.positional_embedding)
        for blk in self.transformer.resblocks:
            x = blk(x)
        return self.ln_post(x[:, 0]) @ self.proj


class OpenAIClip(nn.Module):
    """The `clip` package's CLIP for ViT-B/32, written from its state dict layout: image tower
    as OpenAIVisual, text tower 12 x 512 with a causal mask, pooled at the highest token id."""

    def __init__(self, vocab=49408, ctx=77, width=512, layers=12, heads=8, embed=512):
        super().__init__()
        self.visual = OpenAIVisual(out=embed)
        self.transformer = OpenAITransformer(width, layers, heads)
        self.token_embedding = nn.Embedding(vocab, width)
        self.positional_embedding = nn.Parameter(torch.randn(ctx, width) * 0.01)
        self.ln_final = nn.LayerNorm(width)
        self.text_projection = nn.Parameter(torch.randn(width, embed) * width ** -0.5)
        self.logit_scale = nn.Parameter(torch.tensor(math.log(1 / 0.07)))
        self.register_buffer("causal", torch.full((ctx, ctx), float("-inf")).triu(1), persistent=False)

    def encode_image(self, x):
        return self.visual(x)

    def encode_text(self, ids):
        x = self.token_embedding(ids) + self.positional_embedding
        for blk in self.transformer.resblocks:
            x = blk(x, add_mask=self.causal)
        x = self.ln_final(x)
        return x[torch.arange(x.shape[0]), ids.argmax(dim=-1)] @ self.text_projection


OPENAI_CLIP_PREFIXES = ("net.module.rgb_encoder.model.", "net.rgb_encoder.model.", "rgb_encoder.model.", "")
# the `clip` package's TorchScript archive keeps these three as tensors; build_model drops them
OPENAI_IGNORED = (lambda k: k in ("input_resolution", "context_length", "vocab_size"),)


def _block_map(src, dst):
    """(OpenAI resblock key suffix -> transformers CLIPEncoderLayer key suffix), q/k/v split apart."""
    return [(f"{src}.attn.out_proj.{p}", f"{dst}.self_attn.out_proj.{p}") for p in ("weight", "bias")] + \
        [(f"{src}.ln_1.{p}", f"{dst}.layer_norm1.{p}") for p in ("weight", "bias")] + \
        [(f"{src}.ln_2.{p}", f"{dst}.layer_norm2.{p}") for p in ("weight", "bias")] + \
        [(f"{src}.mlp.c_fc.{p}", f"{dst}.mlp.fc1.{p}") for p in ("weight", "bias")] + \
        [(f"{src}.mlp.c_proj.{p}", f"{dst}.mlp.fc2.{p}") for p in ("weight", "bias")]


def openai_to_hf_clip(sd, layers=12):
    """An OpenAI-layout CLIP state dict (checked against OpenAIClip first) -> transformers
    CLIPModel keys: in_proj packs q, k, v (torch's MultiheadAttention order); projections are
    stored transposed (x @ proj) where transformers uses Linear weights (x @ W.T)."""
    hf = {"logit_scale": sd["logit_scale"],
          "text_model.embeddings.token_embedding.weight": sd["token_embedding.weight"],
          "text_model.embeddings.position_embedding.weight": sd["positional_embedding"],
          "text_model.final_layer_norm.weight": sd["ln_final.weight"],
          "text_model.final_layer_norm.bias": sd["ln_final.bias"],
          "text_projection.weight": sd["text_projection"].t().contiguous(),
          "vision_model.embeddings.class_embedding": sd["visual.class_embedding"],
          "vision_model.embeddings.patch_embedding.weight": sd["visual.conv1.weight"],
          "vision_model.embeddings.position_embedding.weight": sd["visual.positional_embedding"],
          "vision_model.pre_layrnorm.weight": sd["visual.ln_pre.weight"],
          "vision_model.pre_layrnorm.bias": sd["visual.ln_pre.bias"],
          "vision_model.post_layernorm.weight": sd["visual.ln_post.weight"],
          "vision_model.post_layernorm.bias": sd["visual.ln_post.bias"],
          "visual_projection.weight": sd["visual.proj"].t().contiguous()}
    for tower_src, tower_dst in (("transformer", "text_model"), ("visual.transformer", "vision_model")):
        for i in range(layers):
            src, dst = f"{tower_src}.resblocks.{i}", f"{tower_dst}.encoder.layers.{i}"
            for a, b in _block_map(src, dst):
                hf[b] = sd[a]
            for p in ("weight", "bias"):
                q, k, v = sd[f"{src}.attn.in_proj_{p}"].chunk(3, dim=0)
                for name, t in (("q", q), ("k", k), ("v", v)):
                    hf[f"{dst}.self_attn.{name}_proj.{p}"] = t.contiguous()
    return hf


def hf_to_openai_clip(hf, layers=12):
    """The inverse of openai_to_hf_clip (make_fake_checkpoints.py writes ETPNav's embedded CLIP)."""
    sd = {"logit_scale": hf["logit_scale"],
          "token_embedding.weight": hf["text_model.embeddings.token_embedding.weight"],
          "positional_embedding": hf["text_model.embeddings.position_embedding.weight"],
          "ln_final.weight": hf["text_model.final_layer_norm.weight"],
          "ln_final.bias": hf["text_model.final_layer_norm.bias"],
          "text_projection": hf["text_projection.weight"].t().contiguous(),
          "visual.class_embedding": hf["vision_model.embeddings.class_embedding"],
          "visual.conv1.weight": hf["vision_model.embeddings.patch_embedding.weight"],
          "visual.positional_embedding": hf["vision_model.embeddings.position_embedding.weight"],
          "visual.ln_pre.weight": hf["vision_model.pre_layrnorm.weight"],
          "visual.ln_pre.bias": hf["vision_model.pre_layrnorm.bias"],
          "visual.ln_post.weight": hf["vision_model.post_layernorm.weight"],
          "visual.ln_post.bias": hf["vision_model.post_layernorm.bias"],
          "visual.proj": hf["visual_projection.weight"].t().contiguous()}
    for tower_src, tower_dst in (("transformer", "text_model"), ("visual.transformer", "vision_model")):
        for i in range(layers):
            src, dst = f"{tower_src}.resblocks.{i}", f"{tower_dst}.encoder.layers.{i}"
            for a, b in _block_map(src, dst):
                sd[a] = hf[b]
            for p in ("weight", "bias"):
                sd[f"{src}.attn.in_proj_{p}"] = torch.cat([hf[f"{dst}.self_attn.{n}_proj.{p}"] for n in "qkv"], 0)
    return sd


# -------------------------------------------------------------------------------------------
# transformers models built from configs (no download)
# -------------------------------------------------------------------------------------------
def clip_config():
    """openai/clip-vit-base-patch32's config: vision 768 x 12, patch 32; text 512 x 12, 77 tokens,
    vocabulary 49408; projections 512; quick GELU. eos_token_id 2 as in that config.json, which
    makes transformers pool at the highest id (ArgMax), as OpenAI's CLIP and the contract do."""
    import transformers as tr
    return tr.CLIPConfig(
        text_config=dict(vocab_size=49408, hidden_size=512, intermediate_size=2048, num_attention_heads=8,
                         num_hidden_layers=12, max_position_embeddings=77, hidden_act="quick_gelu",
                         layer_norm_eps=1e-5, bos_token_id=0, eos_token_id=2, pad_token_id=1, projection_dim=512),
        vision_config=dict(hidden_size=768, intermediate_size=3072, num_attention_heads=12, num_hidden_layers=12,
                           image_size=224, patch_size=32, hidden_act="quick_gelu", layer_norm_eps=1e-5,
                           projection_dim=512),
        projection_dim=512)


def bert_config():
    """bert-base-uncased's config (12 x 768, 12 heads, 3072, vocabulary 30522, 512 positions)."""
    import transformers as tr
    return tr.BertConfig(vocab_size=30522, hidden_size=768, num_hidden_layers=12, num_attention_heads=12,
                         intermediate_size=3072, hidden_act="gelu", max_position_embeddings=512,
                         type_vocab_size=2, layer_norm_eps=1e-12, pad_token_id=0)


def eager(cfg):
    """Plain matmul attention: SDPA's mask handling traces with sizes baked in."""
    cfg._attn_implementation = "eager"
    for sub in ("text_config", "vision_config"):
        if hasattr(cfg, sub):
            getattr(cfg, sub)._attn_implementation = "eager"
    return cfg


def read_safetensors_or_bin(folder):
    """The state dict of a transformers model folder (model.safetensors or pytorch_model.bin)."""
    folder = Path(folder)
    st = folder / "model.safetensors"
    if st.is_file():
        from safetensors.torch import load_file
        return load_file(str(st)), st
    pt = folder / "pytorch_model.bin"
    if pt.is_file():
        return torch_load(pt), pt
    raise LayoutError(f"{folder}: no model.safetensors or pytorch_model.bin (a transformers model folder is needed)")


if __name__ == "__main__":
    sys.exit("torch_layouts.py is a library for export_checkpoints.py and make_fake_checkpoints.py")
