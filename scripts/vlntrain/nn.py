"""Attention and transformer blocks written for the TorchScript ONNX exporter.

nn.MultiheadAttention bakes batch and sequence sizes into its traced reshapes (and its fused
fast path does not export), so attention is computed here from plain Linear layers; every
reshape keeps its dynamic axes as -1 or as a size read from the input. Masks are additive
(-10000, as ETPNav's extend_neg_masks), never -inf, so no attention row can become NaN; they
follow the input's dtype, so a float64 copy of a module (the exporter's reference) computes in
float64 throughout.
"""
import math

import torch
import torch.nn.functional as F
from torch import nn

NEG = -10000.0


def additive_mask(mask, dtype):
    """(B, L) 1 keep / 0 masked -> (B, 1, 1, L) additive: 0 kept, -10000 masked."""
    return (1.0 - mask[:, None, None, :].to(dtype)) * NEG


def positions(ids):
    """0, 1, 2, ... along axis 1 of a (B, L) integer tensor, traced without a fixed size."""
    return torch.cumsum(torch.ones_like(ids), 1) - 1


def lengths_mask(lengths, like_ids):
    """(B,) lengths, (B, L) integer tensor -> (B, L) int64, 1 for the first lengths[b] entries."""
    return (positions(like_ids) < lengths[:, None]).to(torch.int64)


def l2norm(x, eps=1e-12):
    """x / |x| along the last axis; a zero vector stays zero (finite)."""
    return x * torch.rsqrt((x * x).sum(-1, keepdim=True) + eps)


def neighbour_mask(n=12, k=1):
    """Additive (n, n) mask: 0 where view j is within k views of view i (circularly), else -10000
    (the waypoint predictors' attention to neighbouring views, CWP's get_attention_mask)."""
    i = torch.arange(n)
    d = (i[:, None] - i[None, :]).abs()
    return (torch.minimum(d, n - d) > k).to(torch.float32) * NEG


class Attention(nn.Module):
    """Multi-head scaled dot-product attention with an additive mask."""

    def __init__(self, width, heads, ctx_width=None, dropout=0.0):
        super().__init__()
        assert width % heads == 0, (width, heads)
        self.heads, self.dh = heads, width // heads
        self.q = nn.Linear(width, width)
        self.k = nn.Linear(ctx_width or width, width)
        self.v = nn.Linear(ctx_width or width, width)
        self.o = nn.Linear(width, width)
        self.drop = nn.Dropout(dropout)

    def split(self, x):
        return x.reshape(x.shape[0], -1, self.heads, self.dh).transpose(1, 2)

    def kv(self, ctx):
        return self.split(self.k(ctx)), self.split(self.v(ctx))

    def forward(self, x, ctx=None, add_mask=None, kv=None):
        q = self.split(self.q(x))
        k, v = kv if kv is not None else self.kv(x if ctx is None else ctx)
        s = torch.matmul(q, k.transpose(-1, -2)) * (1.0 / math.sqrt(self.dh))
        if add_mask is not None:
            s = s + add_mask
        a = self.drop(torch.softmax(s, -1))
        o = torch.matmul(a, v).transpose(1, 2)
        return self.o(o.reshape(o.shape[0], -1, self.heads * self.dh))


class FeedForward(nn.Module):
    def __init__(self, width, ff, dropout=0.0):
        super().__init__()
        self.fc1 = nn.Linear(width, ff)
        self.fc2 = nn.Linear(ff, width)
        self.drop = nn.Dropout(dropout)

    def forward(self, x):
        return self.drop(self.fc2(F.gelu(self.fc1(x))))


class Block(nn.Module):
    """Transformer layer: post-LN (BERT, ETPNav's encoders, CWP's TRM) or pre-LN (CLIP, ViT)."""

    def __init__(self, width, heads, ff, dropout=0.1, pre_ln=False):
        super().__init__()
        self.pre_ln = pre_ln
        self.attn = Attention(width, heads, dropout=dropout)
        self.ln1 = nn.LayerNorm(width)
        self.ff = FeedForward(width, ff, dropout)
        self.ln2 = nn.LayerNorm(width)
        self.drop = nn.Dropout(dropout)

    def forward(self, x, add_mask=None):
        if self.pre_ln:
            x = x + self.drop(self.attn(self.ln1(x), add_mask=add_mask))
            return x + self.ff(self.ln2(x))
        x = self.ln1(x + self.drop(self.attn(x, add_mask=add_mask)))
        return self.ln2(x + self.ff(x))


class GraphLayer(nn.Module):
    """ETPNav's graph-aware cross-modal layer (GraphLXRTXLayer): cross-attention from the nodes
    to the text, self-attention over the nodes with the graph's spatial relations added to the
    scores (FILD-Nav Eq. 9), feed-forward; post-LN."""

    def __init__(self, width, heads, ff, dropout=0.1):
        super().__init__()
        self.cross = Attention(width, heads, dropout=dropout)
        self.ln_c = nn.LayerNorm(width)
        self.self_attn = Attention(width, heads, dropout=dropout)
        self.ln_s = nn.LayerNorm(width)
        self.ff = FeedForward(width, ff, dropout)
        self.ln_f = nn.LayerNorm(width)
        self.drop = nn.Dropout(dropout)

    def forward(self, x, txt_kv, txt_add_mask, node_add_mask):
        x = self.ln_c(x + self.drop(self.cross(x, add_mask=txt_add_mask, kv=txt_kv)))
        x = self.ln_s(x + self.drop(self.self_attn(x, add_mask=node_add_mask)))
        return self.ln_f(x + self.ff(x))


def conv_bn(cin, cout, k, stride=1, pad=None):
    pad = k // 2 if pad is None else pad
    return nn.Sequential(nn.Conv2d(cin, cout, k, stride, pad, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class ResBlock(nn.Module):
    """ResNet basic block (3x3, BN, ReLU, 3x3, BN, + identity, ReLU)."""

    def __init__(self, c):
        super().__init__()
        self.c1 = conv_bn(c, c, 3)
        self.c2 = nn.Conv2d(c, c, 3, 1, 1, bias=False)
        self.bn = nn.BatchNorm2d(c)

    def forward(self, x):
        return F.relu(x + self.bn(self.c2(self.c1(x))))


def stage(cin, cout, stride=2, blocks=1):
    """A downsampling 3x3 conv and `blocks` residual blocks."""
    return nn.Sequential(conv_bn(cin, cout, 3, stride), *[ResBlock(cout) for _ in range(blocks)])


# -------------------------------------------------------------------------------------------
# Export preparation: BatchNorm folded into the convolutions, weights rounded to float16
# -------------------------------------------------------------------------------------------
def fold_batchnorm(module):
    """Fold every BatchNorm2d that follows a Conv2d (conv_bn's Sequential, ResBlock's c2 / bn)
    into the conv (eval mode; weight * gamma / sqrt(var + eps), bias likewise) and replace it by
    Identity, in place. The function is unchanged; the exporter would fold the same constants,
    but after rounding to float16 the folded weights must be the ones PyTorch holds (what the
    agreement check compares), so the fold happens here, before the rounding."""
    from torch.nn.utils.fusion import fuse_conv_bn_eval
    module.eval()
    for m in list(module.modules()):
        if isinstance(m, nn.Sequential):
            kids = list(m._modules.items())
            for (ka, a), (kb, b) in zip(kids, kids[1:]):
                if isinstance(a, nn.Conv2d) and isinstance(b, nn.BatchNorm2d):
                    m._modules[ka] = fuse_conv_bn_eval(a, b)
                    m._modules[kb] = nn.Identity()
        if isinstance(m, ResBlock) and isinstance(m.bn, nn.BatchNorm2d):
            m.c2 = fuse_conv_bn_eval(m.c2, m.bn)
            m.bn = nn.Identity()
    left = [n for n, m in module.named_modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    if left:
        raise ValueError(f"BatchNorm layers not after a Conv2d, not folded: {left}")
    return module


def round_to_float16(module):
    """Every floating-point parameter and buffer rounded to the nearest float16 value (kept in
    its own dtype), in place: the module then computes exactly what a file with float16 weights
    (cast to float32 when loaded) computes."""
    with torch.no_grad():
        for t in list(module.parameters()) + list(module.buffers()):
            if t.is_floating_point():
                t.copy_(t.to(torch.float16).to(t.dtype))
    return module
