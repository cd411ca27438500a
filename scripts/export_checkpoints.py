#!/usr/bin/env python3
"""Export real checkpoints to vln's module contracts (docs/models.md), for researchers who have them.

    PY=.venv-torch/bin/python    # bash scripts/setup.sh --torch
    $PY scripts/export_checkpoints.py clip   --out models/real --hf DIR      # openai/clip-vit-base-patch32 folder
    $PY scripts/export_checkpoints.py clip   --out models/real --openai ViT-B-32.pt|ckpt.iter*.pth --tokenizer FILE
    $PY scripts/export_checkpoints.py bert   --out models/real --hf DIR [--layers 9]   # bert-base-uncased folder
    $PY scripts/export_checkpoints.py ddppo  --out models/real --ckpt data/ddppo-models/gibson-2plus-resnet50.pth
    $PY scripts/export_checkpoints.py etpnav --out models/real --ckpt ckpt.iter*.pth --etpnav CHECKOUT \\
            [--wp-ckpt data/wp_pred/check_cwp_bestdist_hfov90]
    $PY scripts/export_checkpoints.py contracts        # the contract table this script checks against (JSON)

Then `vln models check models/real` checks every file against its contract. Add --record to
write `<model>.check.safetensors` beside each file: seeded inputs and PyTorch's outputs at two
sizes of every symbolic axis (scripts/check_exports.py and the Rust test use them).

Input layouts (state dict keys and shapes, loaded into this project's own module definitions
in scripts/torch_layouts.py with a strict check: a missing, unexpected or mis-shaped key stops
the export with the full list, nothing is loaded partially):
  clip    transformers CLIPModel folder, ViT-B/32 config (vision 768 x 12, patch 32; text 512 x 12,
          77 tokens; projection 512); its tokenizer.json is copied. Or (--openai) the `clip`
          package's layout ETPNav uses: OpenAI's ViT-B-32.pt (TorchScript archive), a plain state
          dict, or an ETPNav checkpoint (net.rgb_encoder.model.*, fp16 as clip.load leaves it on a
          GPU); converted to transformers' keys and checked against an OpenAI-layout forward.
  bert    transformers BERT folder (BertModel, BertForMaskedLM or BertForPreTraining keys;
          `bert.` prefix, LayerNorm gamma/beta and the cls.* heads / pooler handled); the first
          --layers layers are kept (ETPNav initialises its language encoder from 9).
  ddppo   habitat-baselines' DD-PPO .pth as VLN-CE loads it (actor_critic.net.visual_encoder.*:
          ResNet-50, base 32, GroupNorm 16, compression to 128 x 4 x 4); also an ETPNav
          checkpoint (net.depth_encoder.visual_encoder.*).
  etpnav  ETPNav's ckpt.iter*.pth ({"state_dict": net[.module].vln_bert.* ...}) with the
          checkout's bert_config/bert-base-uncased (config.json, vocab.txt; --task rxr:
          xlm-roberta-base), and optionally the waypoint predictor (["predictor"]["state_dict"]).
          Writes text_encoder, panorama_encoder, planner (and waypoint_predictor).

Where the contract deliberately differs from the original (also in docs/models.md):
  * planner = ETPNav's global branch only (GlocalTextPathNavCMT.forward_navigation, which is the
    whole navigation model ETPNav trains in VLN-CE); step ids above 99 are clamped to the 100
    step embeddings (ETPNav's episodes never get there); masked out of place (below).
  * panorama_encoder: the contract's nav types are 0 pad / 1 candidate / 2 other; ETPNav's
    embedding has two rows (1 candidate, 0 everything else), so 2 and 0 both map to row 0.
  * waypoint_predictor: the logits before TRM_net's final roll by 5 rows (vln's pipeline rolls).
  * dims are fixed by the contracts: 768 hidden (text, panorama, planner), 512 CLIP, 128 depth.

Export hazards handled here:
  * exporter: torch.onnx.export(..., dynamo=False, opset_version=18) (the TorchScript exporter;
    torch 2.15's default dynamo exporter needs onnxscript and names axes itself);
  * in-place masked_fill_ on outputs (ETPNav's logits): the planner wrapper masks out of place
    with torch.where, and the check compares it with the in-place original;
  * nn.MultiheadAttention traces with the batch and sequence sizes baked into its reshapes (and
    its fused fast path does not export): the panorama encoder computes attention itself from
    nn.MultiheadAttention's parameters (in_proj_weight/bias, out_proj); the fast path is off;
  * SDPA attention in transformers traces masks with baked-in sizes: eager attention is used;
  * dynamic axes: every symbolic axis of the contract is declared, and the file is run in
    onnxruntime at two sizes of every symbol against PyTorch (max abs difference <= 1e-4), so
    a size baked in by tracing is caught here, not in `vln`. The reference is the PyTorch module
    run in float64: PyTorch's own float32 run of a 50-layer GroupNorm ResNet is itself ~1e-4 off
    the exact result, as far as onnxruntime's float32 run is (both differences are reported);
  * training checkpoints pickle habitat/yacs config objects: weights_only loading refuses
    them, so they are unpickled with stand-ins for classes that are not installed;
  * a file is written as OUT/<model>.onnx.partial, checked against the contract (names,
    dtypes, ranks, fixed sizes, symbolic axes dynamic and named) and against PyTorch, and only
    then renamed: a refused export leaves nothing behind.
Each file gets the vln.* metadata and, for text models, the checkpoint's own tokenizer.json.

What was checked (scripts/check_exports.py, tests/integration/torch_export.rs): every layout
above except --task rxr, with seeded random-init weights in the published file layouts
(scripts/make_fake_checkpoints.py), exported with torch 2.15.0 / transformers 5.27.1 and run
through vln (`Model::load` + `Model::run`); max abs difference from PyTorch (float64 run; the
float32 run in brackets) over two sizes of every axis:
  clip_image 1.4e-6 (1.9e-6), clip_text 2.4e-6 (2.7e-6)                    HF folder
  clip_image 2.0e-6 (1.9e-6), clip_text 2.3e-6 (2.6e-6)                    --openai, from the ETPNav ckpt
  text_encoder 2.2e-6 (3.5e-6)                                             bert, 9 layers
  depth_encoder 1.3e-5 (7.6e-5) DD-PPO .pth, 1.3e-5 (4.3e-5) ETPNav ckpt
  text_encoder 1.9e-6 (2.6e-6), panorama_encoder 1.4e-6 (1.4e-6), planner 8.3e-7 (7.2e-7),
  waypoint_predictor 4.8e-7 (6.0e-7)                                       etpnav
No released weights were available: no trained checkpoint has been run through this script.
"""
import argparse
import copy
import json
import os
import shutil
import sys
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

try:
    import onnx
    import onnxruntime as ort
    import torch
    from torch import nn
    import torch_layouts as T
    import models_vocab as V
    from vlntrain import models as VM
except ImportError as e:  # pragma: no cover - a clear message instead of a traceback
    sys.exit(f"export_checkpoints: {e.name} is missing: run `bash scripts/setup.sh --torch` and use .venv-torch/bin/python")

TOL = 1e-4
CLIP_CTX = 77

# The contracts this script exports to: a copy of vln's contracts, all twenty-one
# (tests/integration/torch_export.rs checks that the two agree). An input spec with a fourth
# element "optional" may be absent from a file (an ablation variant that does not use it).
# OVL-MAP's four and monoVLN's three (last) are exported only from vln's own (untrained) module
# definitions (scripts/vlntrain/models.py UNTRAINED): no published checkpoint layout is read.
CONTRACTS = {
    "clip_image": ([("rgb", "f32", ["N", 3, 224, 224])], [("image_features", "f32", ["N", 512])]),
    "clip_text": ([("input_ids", "i64", ["N", 77])], [("text_features", "f32", ["N", 512])]),
    "depth_encoder": ([("depth", "f32", ["N", 256, 256, 1])], [("depth_features", "f32", ["N", 128, 4, 4])]),
    "text_encoder": ([("input_ids", "i64", ["B", "T"]), ("attention_mask", "i64", ["B", "T"])],
                     [("text_embeds", "f32", ["B", "T", 768])]),
    "waypoint_predictor": ([("depth_features", "f32", ["B", 12, 128, 4, 4])], [("logits", "f32", ["B", 120, 12])]),
    "panorama_encoder": ([("rgb", "f32", ["B", "L", 512]), ("depth", "f32", ["B", "L", 128]),
                          ("angle", "f32", ["B", "L", 4]), ("nav_types", "i64", ["B", "L"]), ("lengths", "i64", ["B"])],
                         [("pano_embeds", "f32", ["B", "L", 768])]),
    "planner": ([("txt_embeds", "f32", ["B", "T", 768]), ("txt_masks", "i64", ["B", "T"]),
                 ("gmap_step_ids", "i64", ["B", "N"]), ("gmap_img_embeds", "f32", ["B", "N", 768]),
                 ("gmap_pos_fts", "f32", ["B", "N", 7]), ("gmap_masks", "i64", ["B", "N"]),
                 ("gmap_visited_masks", "i64", ["B", "N"]), ("gmap_pair_dists", "f32", ["B", "N", "N"])],
                [("logits", "f32", ["B", "N"])]),
    "semantic_encoder": ([("rgb", "f32", ["N", 3, 224, 224])], [("semantic_features", "f32", ["N", 64, 14, 14])]),
    "mvtopo_fusion": ([("rgb", "f32", ["N", 512]), ("depth", "f32", ["N", 128, 4, 4]),
                       ("semantic", "f32", ["N", 64, 14, 14], "optional")],
                      [("visual", "f32", ["N", 768])]),
    "mvtopo_panorama_encoder": ([("visual", "f32", ["B", "L", 768]), ("angle", "f32", ["B", "L", 4]),
                                 ("nav_types", "i64", ["B", "L"]), ("lengths", "i64", ["B"])],
                                [("pano_embeds", "f32", ["B", "L", 768])]),
    "dinov2": ([("rgb", "f32", ["N", 3, 224, 224])], [("image_features", "f32", ["N", 768])]),
    "landmark_scorer": ([("text_features", "f32", ["B", 512]), ("image_features", "f32", ["B", 512]),
                         ("landmark_features", "f32", ["B", "K", 512])],
                        [("state_features", "f32", ["B", 512]), ("scores", "f32", ["B", "K"])]),
    "fild_waypoint_predictor": ([("rgb", "f32", ["B", 12, 768]), ("depth_features", "f32", ["B", 12, 128, 4, 4]),
                                 ("landmark", "f32", ["B", 12, 512], "optional")],
                                [("logits", "f32", ["B", 120, 12])]),
    "fild_planner": ([("txt_embeds", "f32", ["B", "T", 768]), ("txt_masks", "i64", ["B", "T"]),
                      ("gmap_step_ids", "i64", ["B", "N"]), ("gmap_img_embeds", "f32", ["B", "N", 768]),
                      ("gmap_pos_fts", "f32", ["B", "N", 7]), ("gmap_masks", "i64", ["B", "N"]),
                      ("gmap_visited_masks", "i64", ["B", "N"]), ("gmap_pair_dists", "f32", ["B", "N", "N"]),
                      ("gmap_landmark_fts", "f32", ["B", "N", 512])],
                     [("logits", "f32", ["B", "N"])]),
    # src/agents/ovlmap/contracts.rs; G here is the map's side (cells), S a model's own state size
    "lseg_image": ([("rgb", "f32", ["N", 3, 224, 224])], [("pixel_embeddings", "f32", ["N", 512, "H", "W"])]),
    "ovl_waypoint": ([("map_features", "f32", ["B", "G", "G", 512], "optional"),
                      ("map_mask", "i64", ["B", "G", "G"], "optional"),
                      ("txt_embeds", "f32", ["B", "T", 768]), ("txt_masks", "i64", ["B", "T"]),
                      ("rgb_features", "f32", ["B", 512]), ("depth_features", "f32", ["B", 128, 4, 4]),
                      ("h", "f32", ["B", "S"]), ("c", "f32", ["B", "S"])],
                     [("waypoint", "f32", ["B", 2]), ("stop_logit", "f32", ["B", 1]),
                      ("h_out", "f32", ["B", "S"]), ("c_out", "f32", ["B", "S"])]),
    "pointgoal_policy": ([("depth", "f32", ["B", 256, 256, 1]), ("pointgoal", "f32", ["B", 2]),
                          ("prev_action", "i64", ["B"]), ("rnn_state", "f32", ["B", "S"])],
                         [("logits", "f32", ["B", 4]), ("rnn_state_out", "f32", ["B", "S"])]),
    "ovl_velocity": ([("rgb_features", "f32", ["B", 512]), ("depth_features", "f32", ["B", 128, 4, 4]),
                      ("subgoal", "f32", ["B", 2]), ("prev_velocity", "f32", ["B", 2]),
                      ("h", "f32", ["B", "S"]), ("c", "f32", ["B", "S"])],
                     [("velocity", "f32", ["B", 2]), ("stop_prob", "f32", ["B", 1]),
                      ("h_out", "f32", ["B", "S"]), ("c_out", "f32", ["B", "S"])]),
    # src/agents/monovln/contracts.rs
    "mobilesam_image": ([("rgb", "f32", ["N", 3, 1024, 1024])], [("image_embeddings", "f32", ["N", 256, 64, 64])]),
    "mono_bev_waypoint": ([("bev_features", "f32", ["B", 256, 192, 192])], [("heatmap", "f32", ["B", 192, 192])]),
    "mono_view_encoder": ([("feature_map", "f32", ["N", 256, 32, 32]), ("token_mask", "f32", ["N", 64])],
                          [("view_features", "f32", ["N", 512])]),
}
# symbols a model fixes itself (Contract::model_sizes: a recurrent state's S, LSeg's output grid
# H x W): named (dynamic) in the file, but one size per model, so not varied by SIZES
MODEL_SIZES = ("S", "H", "W")
# the contracts whose `logits` are -inf exactly at visited and padded nodes (Contract::masks_logits)
MASKED_LOGITS = ("planner", "fild_planner")
ONNX_DTYPES = {"f32": onnx.TensorProto.FLOAT, "i64": onnx.TensorProto.INT64}
# two sizes of every symbol (G: the planners' N, graph nodes); the first is also the tracing size
SIZES = [{"N": 2, "B": 2, "T": 9, "L": 7, "G": 5, "K": 3}, {"N": 3, "B": 3, "T": 14, "L": 12, "G": 9, "K": 6}]


def is_optional(spec):
    return len(spec) > 3 and spec[3] == "optional"


def optional_inputs(module, contract):
    """The contract's optional inputs that `module` takes (an ablation variant may lack some)."""
    return [n for n in module.input_names if any(s[0] == n and is_optional(s) for s in CONTRACTS[contract][0])]


def contract_inputs(contract, present=None):
    """The input specs of an export: the required ones, and the optional ones in `present`."""
    ins = CONTRACTS[contract][0]
    present = set(present or ())
    unknown = present - {s[0] for s in ins if is_optional(s)}
    if unknown:
        raise ExportRefused(f"{contract}: {sorted(unknown)} are not optional inputs of the contract")
    return [s for s in ins if not is_optional(s) or s[0] in present]


class ExportRefused(Exception):
    """An ONNX file that does not conform to its contract or does not compute what PyTorch does."""


def fail(msg):
    sys.exit(f"export_checkpoints: {msg}")


# -------------------------------------------------------------------------------------------
# Contract check of an ONNX file (before it is renamed into place)
# -------------------------------------------------------------------------------------------
def contract_problems(model, contract):
    ins, outs = CONTRACTS[contract]
    problems = []

    def dims_of(vi):
        return [d.dim_param if d.HasField("dim_param") else (d.dim_value if d.HasField("dim_value") else None)
                for d in vi.type.tensor_type.shape.dim]

    inits = {i.name for i in model.graph.initializer}
    graph_ins = {v.name: v for v in model.graph.input if v.name not in inits}
    graph_outs = {v.name: v for v in model.graph.output}
    for kind, specs, have in (("input", ins, graph_ins), ("output", outs, graph_outs)):
        for spec in specs:
            name, dtype, dims = spec[:3]
            v = have.get(name)
            if v is None and is_optional(spec):
                continue  # an ablation variant without this input
            if v is None:
                problems.append(f"{kind} `{name}` missing (the file has {', '.join(have) or 'none'})")
                continue
            et = v.type.tensor_type.elem_type
            if et != ONNX_DTYPES[dtype]:
                problems.append(f"{kind} `{name}`: dtype {onnx.TensorProto.DataType.Name(et)}, contract {dtype}")
            got = dims_of(v)
            if len(got) != len(dims):
                problems.append(f"{kind} `{name}`: rank {len(got)} {got}, contract {dims}")
                continue
            for ax, (want, g) in enumerate(zip(dims, got)):
                if isinstance(want, int) and g != want:
                    problems.append(f"{kind} `{name}` axis {ax}: {g!r}, contract fixes {want}")
                elif isinstance(want, str) and g != want:
                    what = f"fixed {g}" if isinstance(g, int) else repr(g)
                    problems.append(f"{kind} `{name}` axis {ax}: {what}, contract has the dynamic axis {want}")
        extra = [n for n in have if n not in {s[0] for s in specs}]
        problems += [f"{kind} `{n}` is not in the contract" for n in extra]
    return problems


# -------------------------------------------------------------------------------------------
def quiet_tracing():
    """The legacy exporter's deprecation notice and the tracer's warnings about Python values
    (sizes it treats as constants) are expected: the two-size check below is what decides."""
    warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"torch\.onnx")
    warnings.filterwarnings("ignore", message=r".*legacy TorchScript-based ONNX export.*")
    warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
    warnings.filterwarnings("ignore", category=UserWarning, module=r"torch\.onnx")


def no_fastpath():
    if hasattr(torch.backends, "mha") and hasattr(torch.backends.mha, "set_fastpath_enabled"):
        torch.backends.mha.set_fastpath_enabled(False)


def as_tuple(x):
    if torch.is_tensor(x):
        return (x,)
    return tuple(x)


def max_abs_diff(ref, got):
    """Largest |ref - got| over finite entries; inf if the non-finite entries differ."""
    fin = np.isfinite(ref)
    if ref.shape != got.shape or not np.array_equal(fin, np.isfinite(got)) or \
            not np.array_equal(ref[~fin], got[~fin]):
        return float("inf")
    return float(np.max(np.abs(ref[fin].astype(np.float64) - got[fin]), initial=0.0))


def masked_logits_problems(logits, masks, visited):
    """A planner's `logits` must be -inf exactly where a node is visited or padding and finite
    everywhere else (vln refuses any other non-finite output)."""
    bad = (visited != 0) | (masks == 0)
    problems = []
    if not np.all(np.isneginf(logits[bad])):
        problems.append(f"{int(np.sum(~np.isneginf(logits[bad])))} visited/padded entries are not -inf")
    if not np.all(np.isfinite(logits[~bad])):
        problems.append(f"{int(np.sum(~np.isfinite(logits[~bad])))} other entries are not finite")
    return problems


FP16_MIN_ELEMENTS = 1024  # float initializers at least this large are stored as float16


def weights_to_float16(model, min_elements=FP16_MIN_ELEMENTS):
    """Store every float32 initializer of at least `min_elements` values as float16, read
    through a Cast to float32 under its original name (so every node, and the contract's
    float32 inputs and outputs, stay as they are). Each converted initializer must already be
    a float16 value (export(fp16=True) rounds the module before tracing): one that is not is a
    constant the tracer derived from the weights, which the PyTorch reference would not share,
    and the export is refused. Returns (initializers converted, values converted, values left
    float32)."""
    from onnx import helper, numpy_helper
    g = model.graph
    taken = {i.name for i in g.initializer} | {v.name for v in g.input} | {o for n in g.node for o in n.output}
    keep, casts, n_conv, v_conv, v_left = [], [], 0, 0, 0
    for init in g.initializer:
        if init.data_type != onnx.TensorProto.FLOAT:
            keep.append(init)
            continue
        arr = numpy_helper.to_array(init)
        if arr.size < min_elements:
            keep.append(init)
            v_left += arr.size
            continue
        half = arr.astype(np.float16)
        if not np.array_equal(half.astype(np.float32), arr):
            raise ExportRefused(f"initializer `{init.name}` {list(arr.shape)} is not float16-exact: a constant derived "
                                f"from the weights while tracing (only parameters are rounded before the export)")
        name = init.name + "__fp16"
        while name in taken:
            name += "_"
        taken.add(name)
        keep.append(numpy_helper.from_array(half, name))
        casts.append(helper.make_node("Cast", [name], [init.name], to=onnx.TensorProto.FLOAT, name=f"{name}__cast"))
        n_conv += 1
        v_conv += arr.size
    del g.initializer[:]
    g.initializer.extend(keep)
    nodes = casts + list(g.node)
    del g.node[:]
    g.node.extend(nodes)
    return n_conv, v_conv, v_left


def prepare_fp16(module):
    """A copy of `module` with BatchNorm folded into its convolutions and every weight rounded
    to float16: what the float16 file computes, and the reference it is checked against."""
    from vlntrain.nn import fold_batchnorm, round_to_float16
    return round_to_float16(fold_batchnorm(copy.deepcopy(module).eval()))


def trace(module, contract, case, tmp, optional=(), fp16=False):
    """The traced ONNX model of `module` (already rounded when `fp16`) on the inputs `case`,
    written to `tmp` and read back, with float16 weights when `fp16`: the graph `export` checks
    and scripts/recover_checkpoints.py maps back to a state dict. Returns (model, parameter
    values, the vln.weights metadata)."""
    ins, outs = contract_inputs(contract, optional), CONTRACTS[contract][1]
    names_in, names_out = [s[0] for s in ins], [s[0] for s in outs]
    dynamic = {n: {ax: d for ax, d in enumerate(dims) if isinstance(d, str)} for n, _, dims, *_ in ins + outs}
    dynamic = {n: d for n, d in dynamic.items() if d}
    no_fastpath()
    quiet_tracing()
    module.eval()
    with torch.no_grad():
        torch.onnx.export(module, case, str(tmp), input_names=names_in, output_names=names_out,
                          dynamic_axes=dynamic, opset_version=18, do_constant_folding=True, dynamo=False)
    m = onnx.load(str(tmp))
    params = sum(int(np.prod(t.dims)) for t in m.graph.initializer)
    weights = {}
    if fp16:
        n_conv, v_conv, v_left = weights_to_float16(m)
        weights = {"vln.weights": f"float16 ({v_conv} values in {n_conv} initializers; {v_left} values in "
                                  f"initializers under {FP16_MIN_ELEMENTS} values stay float32)"}
    return m, params, weights


def export(module, contract, path, make_inputs, variant="", meta=None, reference=None, record=False, sizes=None,
           optional=(), fp16=False):
    """Export `module` to `path` under `contract`: trace at the first size, check the file
    against the contract, run it in onnxruntime at every size against PyTorch (and, where
    given, `reference`: the original computation the wrapper stands for), then rename.
    `optional`: the contract's optional inputs this export has (its forward takes them, in
    contract order, after the required ones); `make_inputs` makes exactly those inputs.
    `fp16`: weights stored as float16 (weights_to_float16); the module is first rounded the
    same way (prepare_fp16), and that rounded module is PyTorch's side of the agreement check."""
    if fp16:
        module = prepare_fp16(module)
    names_out = [s[0] for s in CONTRACTS[contract][1]]
    names_in = [s[0] for s in contract_inputs(contract, optional)]
    sizes = sizes or SIZES
    path = Path(path)
    tmp = path.with_name(path.name + ".partial")
    module.eval()
    cases = [make_inputs(s) for s in sizes]
    try:
        m, params, weights = trace(module, contract, cases[0], tmp, optional, fp16)
        for k, v in {"vln.contract": contract, "vln.size": "checkpoint", "vln.variant": variant or "default",
                     "vln.parameters": str(params), **weights, **(meta or {})}.items():
            p = m.metadata_props.add()
            p.key, p.value = k, str(v)
        onnx.save(m, str(tmp))
        problems = contract_problems(m, contract)
        if problems:
            raise ExportRefused(f"{path.name}: the export does not conform to the `{contract}` contract:\n  "
                                + "\n  ".join(problems))
        so = ort.SessionOptions()
        so.log_severity_level = 4  # failures are reported below, with the size that failed
        sess = ort.InferenceSession(str(tmp), so, providers=["CPUExecutionProvider"])
        exact = copy.deepcopy(module).double().eval()
        worst = {n: 0.0 for n in names_out}
        worst32 = {n: 0.0 for n in names_out}
        record_tensors = {}
        for ci, (full, case) in enumerate(zip(sizes, cases)):
            size = ", ".join(f"{k}={v}" for k, v in symbol_sizes(contract, full).items())
            with torch.no_grad():
                ref32 = [t.numpy() for t in as_tuple(module(*case))]
                ref = [t.float().numpy() for t in as_tuple(exact(*[x.double() if x.is_floating_point() else x
                                                                     for x in case]))]
                if reference is not None:
                    orig = [t.numpy() for t in as_tuple(reference(*case))]
                    for n, r, o in zip(names_out, ref32, orig):
                        d = max_abs_diff(o, r)
                        if d > 1e-5:
                            raise ExportRefused(f"{path.name}: the export wrapper differs from the original "
                                                f"computation in `{n}` by {d:g} at size {size}")
            try:
                got = sess.run(names_out, {n: t.numpy() for n, t in zip(names_in, case)})
            except Exception as e:  # noqa: BLE001 - e.g. a reshape to the tracing size
                raise ExportRefused(f"{path.name}: onnxruntime cannot run the export at size {size}: {e}") from e
            for n, g in zip(names_out, got):
                if contract in MASKED_LOGITS and n == "logits":
                    feeds = dict(zip(names_in, case))
                    problems = masked_logits_problems(g, feeds["gmap_masks"].numpy(), feeds["gmap_visited_masks"].numpy())
                elif not np.all(np.isfinite(g)):
                    problems = [f"{int(np.sum(~np.isfinite(g)))} non-finite values"]
                else:
                    problems = []
                if problems:
                    raise ExportRefused(f"{path.name}: output `{n}` at size {size}: " + "; ".join(problems))
            for n, r, r32, g in zip(names_out, ref, ref32, got):
                d = max_abs_diff(r, g)
                if not d <= TOL:
                    raise ExportRefused(f"{path.name}: output `{n}` differs from PyTorch by {d:g} at size {size} "
                                        f"(shapes {list(r.shape)} / {list(g.shape)}; more than {TOL:g})")
                worst[n] = max(worst[n], d)
                worst32[n] = max(worst32[n], max_abs_diff(r32, g))
            if record:
                for n, t in zip(names_in, case):
                    record_tensors[f"case{ci}.in.{n}"] = t.detach().contiguous()
                for n, r, r32 in zip(names_out, ref, ref32):
                    record_tensors[f"case{ci}.out.{n}"] = torch.from_numpy(np.ascontiguousarray(r))
                    record_tensors[f"case{ci}.torch32.{n}"] = torch.from_numpy(np.ascontiguousarray(r32))
        del exact
        if record:
            from safetensors.torch import save_file
            save_file(record_tensors, str(path.with_name(path.stem + ".check.safetensors")),
                      metadata={"contract": contract, "cases": str(len(cases)),
                                "sizes": json.dumps([symbol_sizes(contract, s) for s in sizes]),
                                "python_max_abs_diff": json.dumps(worst),
                                "python_max_abs_diff_vs_torch_float32": json.dumps(worst32)})
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    diffs = ", ".join(f"{n} {worst[n]:.2e} (PyTorch float32: {worst32[n]:.2e})" for n in names_out)
    shown = "; ".join(", ".join(f"{k}={v}" for k, v in symbol_sizes(contract, s).items()) for s in sizes)
    print(f"export_checkpoints: {path} ({params:,} parameters) matches PyTorch at sizes {shown}: "
          f"max abs difference {diffs}", flush=True)
    return {"vs_float64": worst, "vs_float32": worst32, "bytes": path.stat().st_size, "parameters": params}


def symbol_sizes(contract, size):
    """The sizes of the contract's own symbols in one SIZES entry (the planners' N is G)."""
    ins, outs = CONTRACTS[contract]
    syms = sorted({d for _, _, dims, *_ in ins + outs for d in dims if isinstance(d, str)} - set(MODEL_SIZES))
    return {k: size["G" if (k == "N" and contract in MASKED_LOGITS) else k] for k in syms}


def gen(seed):
    return torch.Generator().manual_seed(seed)


def lengths_for(b, t, g):
    """One full row, the others random lengths >= 2 (padding in every row but the first)."""
    lens = torch.randint(2, t + 1, (b,), generator=g)
    lens[0] = t
    return lens


def seq_mask(lens, t):
    return (torch.arange(t)[None, :] < lens[:, None]).to(torch.int64)


# -------------------------------------------------------------------------------------------
# CLIP (transformers)
# -------------------------------------------------------------------------------------------
class ClipImage(nn.Module):
    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, rgb):
        out = self.model.get_image_features(pixel_values=rgb)
        return out if torch.is_tensor(out) else out.pooler_output


class ClipText(nn.Module):
    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, input_ids):
        out = self.model.get_text_features(input_ids=input_ids)
        return out if torch.is_tensor(out) else out.pooler_output


HF_IGNORED = (lambda k: k.endswith("embeddings.position_ids"),)  # a buffer older files carry


def hf_folder(a):
    if not a.hf:
        fail(f"{a.what}: --hf DIR (a transformers model folder) is required")
    d = Path(a.hf)
    if not (d / "config.json").is_file():
        fail(f"{d}: no config.json (a transformers model folder is needed)")
    return d


def copy_tokenizer(src_dir, dst, build=None):
    """The checkpoint's own tokenizer.json, else one built by `build()` (a transformers tokenizer)."""
    src = Path(src_dir) / "tokenizer.json"
    if src.is_file():
        shutil.copyfile(src, dst)
    elif build is not None:
        build().backend_tokenizer.save(str(dst))
    else:
        fail(f"{src_dir}: no tokenizer.json")
    return dst


def openai_state(path):
    """The `clip` package's files: OpenAI's TorchScript archive (ViT-B-32.pt), a plain state dict,
    or a training checkpoint that embeds one (ETPNav's net.rgb_encoder.model.*)."""
    try:
        return torch.jit.load(str(path), map_location="cpu").state_dict()
    except Exception:  # noqa: BLE001 - not a TorchScript archive
        ck = T.torch_load(path)
        return checkpoint_state(ck, path)


class Encode(nn.Module):
    def __init__(self, fn):
        super().__init__()
        self.fn = fn

    def forward(self, x):
        return self.fn(x)


def export_clip(a, out):
    import transformers as tr
    refs = {}
    if a.openai:
        state = openai_state(a.openai)
        prefix = a.prefix
        if prefix is None:
            prefix = next((p for p in T.OPENAI_CLIP_PREFIXES if p + "visual.conv1.weight" in state), None)
            if prefix is None:
                fail(f"{a.openai}: no OpenAI CLIP weights (no key ending in visual.conv1.weight under "
                     f"{', '.join(repr(p) for p in T.OPENAI_CLIP_PREFIXES)})")
        sub = T.sub_state(state, prefix) if prefix else state
        oa = T.load_strict(T.OpenAIClip(), sub, f"{a.openai} (keys under {prefix!r})" if prefix else str(a.openai),
                           "OpenAI CLIP ViT-B/32", T.OPENAI_IGNORED).float().eval()
        model = tr.CLIPModel(T.eager(T.clip_config())).eval()
        model.load_state_dict(T.openai_to_hf_clip(oa.state_dict()), strict=True)
        if not a.tokenizer:
            fail("clip --openai: the clip package has no tokenizer.json; give --tokenizer FILE (CLIP's, e.g. the "
                 "tokenizer.json of openai/clip-vit-base-patch32)")
        tok = out / "clip_text.tokenizer.json"
        shutil.copyfile(a.tokenizer, tok)
        refs = {"image": Encode(oa.encode_image), "text": Encode(oa.encode_text)}
        source = str(a.openai)
    else:
        d = hf_folder(a)
        cfg = T.eager(tr.CLIPConfig.from_pretrained(str(d)))
        v, t = cfg.vision_config, cfg.text_config
        if (v.image_size, v.patch_size, cfg.projection_dim) != (224, 32, 512) or t.max_position_embeddings != CLIP_CTX:
            fail(f"{d}: a CLIP with image {v.image_size}, patch {v.patch_size}, projection {cfg.projection_dim}, "
                 f"context {t.max_position_embeddings}; the contracts need ViT-B/32 (224, 32, 512, 77)")
        model = tr.CLIPModel(cfg).eval()
        state, src = T.read_safetensors_or_bin(d)
        T.load_strict(model, state, src, "transformers CLIPModel", HF_IGNORED)
        tok = copy_tokenizer(d, out / "clip_text.tokenizer.json", lambda: tr.AutoTokenizer.from_pretrained(str(d)))
        source = str(d)
    vocab = model.config.text_config.vocab_size
    res = {}

    def images(s):
        return (torch.randn(s["N"], 3, 224, 224, generator=gen(10 + s["N"])),)
    res["clip_image"] = export(ClipImage(model), "clip_image", out / "clip_image.onnx", images, record=a.record,
                               meta={"vln.source": source}, reference=refs.get("image"))

    def ids(s):
        n, g = s["N"], gen(20 + s["N"])
        x = torch.zeros(n, CLIP_CTX, dtype=torch.int64)
        for i in range(n):
            ln = int(torch.randint(3, 30, (1,), generator=g)) + 10 * i
            x[i, 0] = vocab - 2  # <|startoftext|>
            x[i, 1:ln] = torch.randint(1, vocab - 2, (ln - 1,), generator=g)
            x[i, ln] = vocab - 1  # <|endoftext|>: the highest id, found with ArgMax
        return (x,)
    res["clip_text"] = export(ClipText(model), "clip_text", out / "clip_text.onnx", ids, record=a.record,
                              meta={"vln.source": source, "vln.tokenizer": "clip", "vln.pad_id": 0},
                              reference=refs.get("text"))
    return res, {"clip_text": tok}


# -------------------------------------------------------------------------------------------
# BERT (transformers)
# -------------------------------------------------------------------------------------------
class Bert(nn.Module):
    def __init__(self, bert):
        super().__init__()
        self.bert = bert

    def forward(self, input_ids, attention_mask):
        return self.bert(input_ids=input_ids, attention_mask=attention_mask).last_hidden_state


def text_inputs(vocab, cls_id, sep_id, pad_id, seed):
    def make(s):
        b, t = s["B"], s["T"]
        g = gen(seed + 100 * b + t)
        lens = lengths_for(b, t, g)
        ids = torch.randint(5, vocab, (b, t), generator=g)
        ids[:, 0] = cls_id
        ids[torch.arange(b), lens - 1] = sep_id
        mask = seq_mask(lens, t)
        ids = torch.where(mask.bool(), ids, torch.full_like(ids, pad_id))
        return ids, mask
    return make


def bert_state(state):
    """BertModel keys from a BertModel / BertForMaskedLM / BertForPreTraining file."""
    state = T.legacy_layernorm_names(state)
    if any(k.startswith("bert.") for k in state):
        state = {(k[5:] if k.startswith("bert.") else k): v for k, v in state.items()}
    return state


def export_bert(a, out):
    import transformers as tr
    d = hf_folder(a)
    cfg = T.eager(tr.BertConfig.from_pretrained(str(d)))
    if cfg.hidden_size != 768:
        fail(f"{d}: hidden size {cfg.hidden_size}; the text_encoder contract fixes 768")
    bert = tr.BertModel(cfg, add_pooling_layer=False).eval()
    state, src = T.read_safetensors_or_bin(d)
    n_all = cfg.num_hidden_layers
    keep = a.layers or n_all
    if not 1 <= keep <= n_all:
        fail(f"--layers {keep}: the checkpoint has {n_all} layers")
    # the full layout is checked; the pooler, the pre-training heads and the layers beyond
    # --layers are part of the file but not of the text encoder
    ignored = HF_IGNORED + (lambda k: k.startswith("cls.") or k.startswith("pooler."),)
    T.load_strict(bert, bert_state(state), src, "transformers BertModel", ignored)
    bert.encoder.layer = bert.encoder.layer[:keep]
    bert.config.num_hidden_layers = keep
    tok = copy_tokenizer(d, out / "text_encoder.tokenizer.json", lambda: tr.AutoTokenizer.from_pretrained(str(d)))
    tj = json.loads(Path(tok).read_text(encoding="utf-8"))["model"]["vocab"]
    make = text_inputs(cfg.vocab_size, tj.get("[CLS]", 101), tj.get("[SEP]", 102), tj.get("[PAD]", 0), 30)
    res = {"text_encoder": export(Bert(bert), "text_encoder", out / "text_encoder.onnx", make, variant="r2r",
                                  record=a.record, meta={"vln.source": str(d), "vln.tokenizer": "bert",
                                                         "vln.pad_id": tj.get("[PAD]", 0), "vln.layers": keep})}
    return res, {"text_encoder": tok}


# -------------------------------------------------------------------------------------------
# DD-PPO depth encoder
# -------------------------------------------------------------------------------------------
def checkpoint_state(ckpt, path):
    if isinstance(ckpt, dict) and isinstance(ckpt.get("state_dict"), dict):
        return ckpt["state_dict"]
    if isinstance(ckpt, dict) and all(torch.is_tensor(v) for v in ckpt.values()):
        return ckpt
    fail(f"{path}: no state_dict in the checkpoint (top-level keys: {list(ckpt)[:10] if isinstance(ckpt, dict) else type(ckpt)})")


def export_ddppo(a, out):
    if not a.ckpt:
        fail("ddppo: --ckpt FILE (gibson-2plus-resnet50.pth or an ETPNav checkpoint) is required")
    state = checkpoint_state(T.torch_load(a.ckpt), a.ckpt)
    prefix = a.prefix or T.find_prefix(state, T.DDPPO_PREFIXES, a.ckpt, "DD-PPO depth encoder")
    enc = T.load_strict(T.DdppoDepthEncoder(), T.sub_state(state, prefix), f"{a.ckpt} (keys under {prefix!r})",
                        "DD-PPO ResNet-50 ResNetEncoder").eval()

    def depth(s):
        return (torch.rand(s["N"], 256, 256, 1, generator=gen(40 + s["N"])),)
    return {"depth_encoder": export(enc, "depth_encoder", out / "depth_encoder.onnx", depth, record=a.record,
                                    meta={"vln.source": str(a.ckpt), "vln.state_prefix": prefix})}, {}


# -------------------------------------------------------------------------------------------
# ETPNav
# -------------------------------------------------------------------------------------------
class EtpText(nn.Module):
    def __init__(self, m):
        super().__init__()
        self.m = m

    def forward(self, input_ids, attention_mask):
        return self.m.forward_text(input_ids, attention_mask)


class EtpPano(nn.Module):
    def __init__(self, m):
        super().__init__()
        self.m = m

    def forward(self, rgb, depth, angle, nav_types, lengths):
        # contract 1 candidate -> ETPNav 1; 2 other and 0 padding -> ETPNav 0
        return self.m.forward_panorama(rgb, depth, angle, (nav_types == 1).to(torch.int64), lengths)


class EtpPlanner(nn.Module):
    """ETPNav's global branch, masked out of place (its own code uses masked_fill_)."""

    def __init__(self, m):
        super().__init__()
        self.m = m

    def logits(self, txt_embeds, txt_masks, gmap_step_ids, gmap_img_embeds, gmap_pos_fts, gmap_masks, gmap_pair_dists):
        steps = torch.clamp(gmap_step_ids, max=self.m.config.max_action_steps - 1)
        return self.m.forward_global_logits(txt_embeds, txt_masks, steps, gmap_img_embeds, gmap_pos_fts,
                                            gmap_masks, gmap_pair_dists)

    def forward(self, txt_embeds, txt_masks, gmap_step_ids, gmap_img_embeds, gmap_pos_fts, gmap_masks,
                gmap_visited_masks, gmap_pair_dists):
        lg = self.logits(txt_embeds, txt_masks, gmap_step_ids, gmap_img_embeds, gmap_pos_fts, gmap_masks, gmap_pair_dists)
        bad = gmap_visited_masks.bool() | ~gmap_masks.bool()
        return torch.where(bad, torch.full_like(lg, float("-inf")), lg)

    def original(self, txt_embeds, txt_masks, gmap_step_ids, gmap_img_embeds, gmap_pos_fts, gmap_masks,
                 gmap_visited_masks, gmap_pair_dists):
        """ETPNav's forward_navigation masking, in place (eager only; the reference of the check)."""
        lg = self.logits(txt_embeds, txt_masks, gmap_step_ids, gmap_img_embeds, gmap_pos_fts, gmap_masks, gmap_pair_dists)
        lg.masked_fill_(gmap_visited_masks.bool(), -float("inf"))
        lg.masked_fill_(gmap_masks.bool().logical_not(), -float("inf"))
        return lg


def pano_inputs(seed):
    def make(s):
        b, L = s["B"], s["L"]
        g = gen(seed + 100 * b + L)
        lens = lengths_for(b, L, g)
        valid = seq_mask(lens, L)
        nav = torch.where(torch.rand(b, L, generator=g) < 0.4, 1, 2) * valid
        heading = torch.rand(b, L, generator=g) * 2 * np.pi
        angle = torch.stack([heading.sin(), heading.cos(), torch.zeros_like(heading), torch.ones_like(heading)], -1)
        return (torch.randn(b, L, 512, generator=g), torch.rand(b, L, 128, generator=g), angle,
                nav.to(torch.int64), lens.to(torch.int64))
    return make


def planner_inputs(seed):
    def make(s):
        b, t = s["B"], s["T"]
        n = s["G"]
        g = gen(seed + 100 * b + n)
        tmask = seq_mask(lengths_for(b, t, g), t)
        nmask = seq_mask(lengths_for(b, n, g), n)
        steps = torch.randint(0, 12, (b, n), generator=g)
        steps[0, -1] = 150  # beyond ETPNav's 100 step embeddings: clamped
        visited = (torch.rand(b, n, generator=g) < 0.4).to(torch.int64)
        visited[:, 0] = 0  # the stop node
        dists = torch.rand(b, n, n, generator=g)
        dists = (dists + dists.transpose(1, 2)) / 2 * (1 - torch.eye(n))
        return (torch.randn(b, t, 768, generator=g), tmask, steps * nmask, torch.randn(b, n, 768, generator=g),
                torch.randn(b, n, 7, generator=g), nmask, visited * nmask, dists)
    return make


def etpnav_bert_dir(a):
    if not a.etpnav:
        fail("etpnav: --etpnav CHECKOUT (the ETPNav checkout, for bert_config/) is required")
    sub = "xlm-roberta-base" if a.task == "rxr" else "bert-base-uncased"
    d = Path(a.etpnav)
    for cand in (d / "bert_config" / sub, d):
        if (cand / "config.json").is_file():
            return cand
    fail(f"{d}: no bert_config/{sub}/config.json (ETPNav builds its transformer from that config)")


def export_etpnav(a, out):
    import transformers as tr
    res, toks = {}, {}
    cfg_dir = etpnav_bert_dir(a)
    bert_json = json.loads((cfg_dir / "config.json").read_text())
    cfg = T.EtpConfig(bert_json, a.num_l_layers, a.num_pano_layers, a.num_x_layers, rxr=a.task == "rxr")
    if cfg.hidden_size != 768:
        fail(f"{cfg_dir}: hidden size {cfg.hidden_size}; the contracts fix 768")
    if a.ckpt:
        state = checkpoint_state(T.torch_load(a.ckpt), a.ckpt)
        prefix = a.prefix or T.find_prefix(state, T.ETP_PREFIXES, a.ckpt, "ETPNav vln_bert")
        net = T.load_strict(T.EtpVlnBert(cfg), T.sub_state(state, prefix), f"{a.ckpt} (keys under {prefix!r})",
                            "ETPNav GlocalTextPathNavCMT (global branch)").eval()
        stem = "text_encoder_rxr" if a.task == "rxr" else "text_encoder"
        tok_path = out / f"{stem}.tokenizer.json"
        if (cfg_dir / "tokenizer.json").is_file():
            shutil.copyfile(cfg_dir / "tokenizer.json", tok_path)
        else:
            tr.BertTokenizer.from_pretrained(str(cfg_dir)).backend_tokenizer.save(str(tok_path))
        toks[stem] = tok_path
        tv = json.loads(tok_path.read_text(encoding="utf-8"))["model"]["vocab"]
        tv = tv if isinstance(tv, dict) else {p[0]: i for i, p in enumerate(tv)}
        if a.task == "rxr":
            cls_id, sep_id, pad_id = tv.get("<s>", 0), tv.get("</s>", 2), tv.get("<pad>", 1)
        else:
            cls_id, sep_id, pad_id = tv.get("[CLS]", 101), tv.get("[SEP]", 102), tv.get("[PAD]", 0)
        if len(tv) > cfg.vocab_size:
            fail(f"{tok_path}: {len(tv)} tokens, the checkpoint's embedding has {cfg.vocab_size} rows")
        meta = {"vln.source": str(a.ckpt), "vln.state_prefix": prefix}
        res["text_encoder"] = export(EtpText(net), "text_encoder", out / f"{stem}.onnx",
                                     text_inputs(cfg.vocab_size, cls_id, sep_id, pad_id, 50), variant=a.task,
                                     record=a.record, meta={**meta, "vln.tokenizer": "xlmr" if a.task == "rxr" else "bert",
                                                            "vln.pad_id": pad_id})
        res["panorama_encoder"] = export(EtpPano(net), "panorama_encoder", out / "panorama_encoder.onnx",
                                         pano_inputs(60), record=a.record, meta=meta)
        planner = EtpPlanner(net)
        res["planner"] = export(planner, "planner", out / "planner.onnx", planner_inputs(70), record=a.record,
                                meta=meta, reference=planner.original)
    if a.wp_ckpt:
        ck = T.torch_load(a.wp_ckpt)
        if isinstance(ck, dict) and isinstance(ck.get("predictor"), dict) and "state_dict" in ck["predictor"]:
            wstate = ck["predictor"]["state_dict"]
        else:
            wstate = checkpoint_state(ck, a.wp_ckpt)
        if any(k.startswith("module.") for k in wstate):  # saved from DataParallel
            wstate = T.sub_state(wstate, "module.")
        wp = T.load_strict(T.TrmWaypointPredictor(), wstate, a.wp_ckpt, "ETPNav BinaryDistPredictor_TRM").eval()

        def feats(s):
            return (torch.relu(torch.randn(s["B"], 12, 128, 4, 4, generator=gen(80 + s["B"]))),)
        res["waypoint_predictor"] = export(wp, "waypoint_predictor", out / "waypoint_predictor.onnx", feats,
                                           record=a.record, meta={"vln.source": str(a.wp_ckpt)})
    if not res:
        fail("etpnav: give --ckpt and/or --wp-ckpt")
    return res, toks


# -------------------------------------------------------------------------------------------
# vln's own trained modules (scripts/vlntrain, scripts/train_models.py)
# -------------------------------------------------------------------------------------------
def image_inputs(seed):
    def make(s):
        return (torch.randn(s["N"], 3, 224, 224, generator=gen(seed + s["N"])),)
    return make


def clip_ids(vocab, seed):
    def make(s):
        n, g = s["N"], gen(seed + s["N"])
        x = torch.zeros(n, CLIP_CTX, dtype=torch.int64)
        for i in range(n):
            ln = int(torch.randint(3, 30, (1,), generator=g)) + 10 * i
            x[i, 0] = vocab - 2  # <|startoftext|>
            x[i, 1:ln] = torch.randint(1, vocab - 2, (ln - 1,), generator=g)
            x[i, ln] = vocab - 1  # <|endoftext|>: the highest id, found with ArgMax
        return (x,)
    return make


def depth_inputs(seed):
    def make(s):
        return (torch.rand(s["N"], 256, 256, 1, generator=gen(seed + s["N"])),)
    return make


def depth_feature_inputs(seed, rgb=False, landmark=False):
    def make(s):
        g = gen(seed + s["B"])
        d = torch.relu(torch.randn(s["B"], 12, 128, 4, 4, generator=g))
        if not rgb:
            return (d,)
        out = (torch.randn(s["B"], 12, 768, generator=g), d)
        return out + ((torch.randn(s["B"], 12, 512, generator=g) * 0.1,) if landmark else ())
    return make


def fusion_inputs(seed, semantic):
    def make(s):
        g = gen(seed + s["N"])
        out = (torch.randn(s["N"], 512, generator=g), torch.rand(s["N"], 128, 4, 4, generator=g))
        return out + ((torch.relu(torch.randn(s["N"], 64, 14, 14, generator=g)),) if semantic else ())
    return make


def mvtopo_pano_inputs(seed):
    pano = pano_inputs(seed)

    def make(s):
        rgb, _, angle, nav, lens = pano(s)
        g = gen(seed + 7 * s["B"] + s["L"])
        return (torch.randn(s["B"], s["L"], 768, generator=g), angle, nav, lens)
    return make


def landmark_scorer_inputs(seed):
    def make(s):
        g = gen(seed + 100 * s["B"] + s["K"])
        lm = torch.randn(s["B"], s["K"], 512, generator=g)
        lm[0, -1] = 0.0  # a zero landmark feature scores 0 (finite)
        return (torch.randn(s["B"], 512, generator=g), torch.randn(s["B"], 512, generator=g), lm)
    return make


def fild_planner_inputs(seed):
    base = planner_inputs(seed)

    def make(s):
        g = gen(seed + 3 * s["B"] + s["G"])
        return base(s) + (torch.randn(s["B"], s["G"], 512, generator=g) * 0.1,)
    return make


def state_inputs(g, b, module, names=("h", "c")):
    return tuple(torch.randn(b, module.state_size, generator=g) * 0.5 for _ in names)


def ovl_waypoint_inputs(seed, module):
    def make(s):
        b, t, n = s["B"], s["T"], s["G"]
        g = gen(seed + 100 * b + 10 * t + n)
        feats = torch.randn(b, n, n, 512, generator=g)
        mask = (torch.rand(b, n, n, generator=g) < 0.6).to(torch.int64)
        mask[-1] = 0  # a row with nothing observed yet
        lens = lengths_for(b, t, g)
        return (feats, mask, torch.randn(b, t, 768, generator=g), seq_mask(lens, t), torch.randn(b, 512, generator=g),
                torch.relu(torch.randn(b, 128, 4, 4, generator=g))) + state_inputs(g, b, module)
    return make


def pointgoal_inputs(seed, module):
    def make(s):
        b = s["B"]
        g = gen(seed + b)
        goal = torch.stack([torch.rand(b, generator=g) * 5.0, (torch.rand(b, generator=g) * 2 - 1) * 3.14159], -1)
        act = torch.arange(b, dtype=torch.int64) % 5  # 0 (start) and actions
        return (torch.rand(b, 256, 256, 1, generator=g), goal, act) + state_inputs(g, b, module, ("rnn_state",))
    return make


def ovl_velocity_inputs(seed, module):
    def make(s):
        b = s["B"]
        g = gen(seed + b)
        goal = torch.stack([torch.rand(b, generator=g) * 3.0, (torch.rand(b, generator=g) * 2 - 1) * 3.14159], -1)
        return (torch.randn(b, 512, generator=g), torch.relu(torch.randn(b, 128, 4, 4, generator=g)), goal,
                torch.rand(b, 2, generator=g)) + state_inputs(g, b, module)
    return make


def sam_inputs(seed):
    def make(s):
        return (torch.randn(s["N"], 3, 1024, 1024, generator=gen(seed + s["N"])),)
    return make


def bev_inputs(seed):
    def make(s):
        g = gen(seed + s["B"])
        x = torch.relu(torch.randn(s["B"], 256, 192, 192, generator=g))
        return (x * (torch.rand(s["B"], 1, 192, 192, generator=g) < 0.5),)  # zero where unobserved
    return make


def view_map_inputs(seed):
    def make(s):
        n, g = s["N"], gen(seed + s["N"])
        mask = (torch.rand(n, 64, generator=g) < 0.5).to(torch.float32)
        mask[-1] = 1.0  # every token masked: the [CLS] token and positions only
        return torch.randn(n, 256, 32, 32, generator=g), mask
    return make


# the large-input contracts are checked at N / B = 2 (the tracing size) and 1, not 2 and 3: the
# agreement recordings of 1024 x 1024 images, 256 x 192 x 192 BEV maps and 512 x H x W pixel
# embeddings stay small
LARGE = ("lseg_image", "mobilesam_image", "mono_bev_waypoint")
LARGE_SIZES = [dict(SIZES[0]), {**SIZES[0], "N": 1, "B": 1}]


def vln_sizes(stem):
    return LARGE_SIZES if VM.STEMS[stem][0] in LARGE else SIZES


TEXT_SPECIALS = {"bert": ("[CLS]", "[SEP]", "[PAD]"), "xlmr": ("<s>", "</s>", "<pad>")}


def vln_inputs(stem, module, arch, tok_json):
    contract = VM.STEMS[stem][0]
    if contract in ("clip_image", "dinov2", "semantic_encoder"):
        return image_inputs(110)
    if contract == "clip_text":
        return clip_ids(arch["vocab"], 120)
    if contract == "depth_encoder":
        return depth_inputs(130)
    if contract == "text_encoder":
        v = tok_json["model"]["vocab"]
        v = v if isinstance(v, dict) else {p[0]: i for i, p in enumerate(v)}
        cls, sep, pad = (v[t] for t in TEXT_SPECIALS[VM.STEMS[stem][3]])
        return text_inputs(arch["vocab"], cls, sep, pad, 140)
    if contract == "waypoint_predictor":
        return depth_feature_inputs(150)
    if contract == "fild_waypoint_predictor":
        return depth_feature_inputs(160, rgb=True, landmark="landmark" in module.input_names)
    if contract == "panorama_encoder":
        return pano_inputs(170)
    if contract == "mvtopo_panorama_encoder":
        return mvtopo_pano_inputs(180)
    if contract == "mvtopo_fusion":
        return fusion_inputs(190, "semantic" in module.input_names)
    if contract == "planner":
        return planner_inputs(200)
    if contract == "fild_planner":
        return fild_planner_inputs(210)
    if contract == "landmark_scorer":
        return landmark_scorer_inputs(220)
    if contract == "lseg_image":
        return image_inputs(230)
    if contract == "ovl_waypoint":
        return ovl_waypoint_inputs(240, module)
    if contract == "pointgoal_policy":
        return pointgoal_inputs(250, module)
    if contract == "ovl_velocity":
        return ovl_velocity_inputs(260, module)
    if contract == "mobilesam_image":
        return sam_inputs(270)
    if contract == "mono_bev_waypoint":
        return bev_inputs(280)
    if contract == "mono_view_encoder":
        return view_map_inputs(290)
    raise ExportRefused(f"{stem}: no input maker for contract {contract}")


def vln_targets(a, d):
    """The (set, stem) checkpoints to export: --only SET or SET/STEM (default: every file of
    the tree, models.file_homes(), and those of models.UNTRAINED whose checkpoints
    <ckpt>/untrained/<stem>.pt exist: the trained tree never needs them)."""
    homes = VM.file_homes()
    sets = {**VM.SETS, VM.UNTRAINED_SET: VM.UNTRAINED}
    if not a.only:
        return list(homes) + [(VM.UNTRAINED_SET, s) for s in VM.UNTRAINED if (d / VM.UNTRAINED_SET / f"{s}.pt").is_file()]
    out = []
    for item in a.only:
        st, _, stem = item.partition("/")
        if st not in sets:
            fail(f"vln: --only {item}: no set `{st}` (sets: {', '.join(sets)}; SET or SET/STEM)")
        stems = [stem] if stem else sets[st]
        bad = [x for x in stems if x not in sets[st]]
        if bad:
            fail(f"vln: --only {item}: set `{st}` has no {', '.join(bad)} (it has {', '.join(sets[st])})")
        out += [(st, x) for x in stems if (st, x) not in out]
    return out


def link_tree(out):
    """Every folder of models.FOLDERS with a relative symlink for each file it shares (the model,
    and a text model's <stem>.tokenizer.json, whose real copy is in shared/), where the file
    exists; .onnx / .tokenizer.json entries a folder should not have are removed (each folder
    holds exactly what its agent variant loads). Returns the links made."""
    homes = VM.file_homes()
    made = []
    for folder, files in VM.FOLDERS.items():
        fd = out / folder
        fd.mkdir(parents=True, exist_ok=True)
        want = {}
        for stem, src in files.items():
            home = homes[(src, stem)]
            want[f"{stem}.onnx"] = None if home == folder else f"../{home}/{stem}.onnx"
            if stem in VM.TOKENIZER_STEMS and folder != "shared":
                want[f"{stem}.tokenizer.json"] = f"../shared/{stem}.tokenizer.json"
        if folder == "shared":  # the real tokenizer files, whichever text models the tree has
            want.update({f"{stem}.tokenizer.json": None for stem in VM.TOKENIZER_STEMS})
        for p in sorted(fd.iterdir()):
            if (p.name.endswith(".onnx") or p.name.endswith(".tokenizer.json")) and p.name not in want:
                p.unlink()
                print(f"export_checkpoints: removed {p} (not a file of `{folder}`)", flush=True)
        for name, target in want.items():
            p = fd / name
            if target is None:
                continue
            if not (fd / target).exists():
                if p.is_symlink():
                    p.unlink()
                continue
            if p.is_symlink() and os.readlink(p) == target:
                continue
            if p.is_symlink() or p.exists():
                p.unlink()
            os.symlink(target, p)
            made.append(str(p))
    return made


def tree_sizes(out, untrained=False):
    """Bytes of every regular file of the tree (symlinks count nothing: the set on disk), the
    agreement-check recordings (*.check.safetensors) apart; the untrained folder (not part of
    the trained tree or its size budget) only with `untrained`, and then only it."""
    files, checks = {}, 0
    for p in sorted(out.rglob("*")):
        if p.is_symlink() or not p.is_file():
            continue
        if (p.relative_to(out).parts[0] == VM.UNTRAINED_SET) != untrained:
            continue
        if p.name.endswith(".check.safetensors"):
            checks += p.stat().st_size
            continue
        files[str(p.relative_to(out))] = p.stat().st_size
    return files, checks


def size_summary(out):
    files, checks = tree_sizes(out)
    total = sum(files.values())
    print(f"export_checkpoints: the model tree {out} on disk (symlinks not counted):", flush=True)
    for k, v in files.items():
        print(f"  {v / 1e6:8.3f} MB  {k}")
    print(f"  {total / 1e6:8.3f} MB  total ({len(files)} files)" +
          (f"; agreement recordings (*.check.safetensors, not part of the set) {checks / 1e6:.1f} MB" if checks else ""),
          flush=True)
    extra, _ = tree_sizes(out, untrained=True)
    if extra:
        print(f"  and {sum(extra.values()) / 1e6:.3f} MB in {VM.UNTRAINED_SET}/ ({len(extra)} files: defined and export-checked "
              f"modules, not trained, not part of the tree)", flush=True)
    return files, total


def export_vln(a, out):
    """Checkpoints of scripts/train_models.py (DIR/<set>/<stem>.pt, format vlntrain/1: stem,
    contract, variant, architecture, state dict) -> the tree OUT/<folder>/<stem>.onnx of
    models.FOLDERS (one folder per agent variant; each file exported once, into the first
    folder that has it, and linked from the others), float16 weights, vln.size = trained; the
    synthetic tokenizer.json files (build_models.py's) in OUT/shared and linked beside every
    text model. The modules of models.UNTRAINED (defined, never trained here) are read from
    DIR/untrained/<stem>.pt where those exist (or with --only untrained[/STEM]) and written to
    OUT/untrained/<stem>.onnx, vln.size = checkpoint, outside the tree's folders and links."""
    if not a.ckpt:
        fail("vln: --ckpt DIR (target/train/ckpt, written by scripts/train_models.py) is required")
    d = Path(a.ckpt)
    if not d.is_dir():
        fail(f"vln: {d} is not a folder")
    targets = vln_targets(a, d)
    missing = [f"{st}/{s}" for st, s in targets if not (d / st / f"{s}.pt").is_file()]
    if missing:
        fail(f"vln: {d} lacks the checkpoints {', '.join(missing)} ({'given with --only' if a.only else 'the whole tree needs all of them; --only SET[/STEM] exports some'})")
    homes = VM.file_homes()
    jobs = []  # every checkpoint is read and loaded strictly before anything is written
    for st, stem in targets:
        path = d / st / f"{stem}.pt"
        contract, variant, cls, tok_kind, _ = VM.STEMS[stem]
        try:
            ck = VM.read_ckpt(path)
        except Exception as e:  # noqa: BLE001 - an unreadable or foreign file
            fail(f"{path}: {e}")
        if ck["stem"] != stem or ck["contract"] != contract:
            fail(f"{path}: holds `{ck['stem']}` ({ck['contract']}), not `{stem}` ({contract})")
        arch = ck["arch"]
        try:
            module = VM.build(stem, arch)
        except TypeError as e:
            fail(f"{path}: architecture {arch} does not build {cls.__name__}: {e}")
        T.load_strict(module, ck["state_dict"], str(path), f"vlntrain `{stem}` ({cls.__name__} {json.dumps(arch, sort_keys=True)})")
        module.eval()
        # the untrained set's files come from checkpoints nothing here has trained: not `trained`
        size = "checkpoint" if st == VM.UNTRAINED_SET else "trained"
        meta = {"vln.size": size, "vln.set": st, "vln.source": str(path), "vln.arch": json.dumps(arch, sort_keys=True),
                "vln.trained": json.dumps(ck["meta"], sort_keys=True)}
        tok_json = None
        if tok_kind:
            tok_json, info = VM.tokenizer_json(tok_kind)
            if info["vocab_size"] != arch.get("vocab"):
                fail(f"{path}: an embedding of {arch.get('vocab')} rows, the {tok_kind} tokenizer has {info['vocab_size']} ids")
            own = path.with_name(f"{stem}.tokenizer.json")
            if own.is_file() and json.loads(own.read_text(encoding="utf-8")) != json.loads(json.dumps(tok_json)):
                fail(f"{own}: the tokenizer the module was trained with differs from build_models.py's {tok_kind} tokenizer")
            meta.update({"vln.tokenizer": tok_kind, "vln.pad_id": info["pad_id"]})
        if hasattr(module, "state_size"):  # a recurrent model's S (vln starts an episode with zeros)
            meta["vln.state_size"] = str(module.state_size)
        optional = optional_inputs(module, contract)
        if tuple(x[0] for x in contract_inputs(contract, optional)) != tuple(module.input_names):
            fail(f"{stem}: the module's inputs {module.input_names} are not the `{contract}` contract's order")
        jobs.append((st, stem, module, arch, tok_json, meta, optional))
    res, toks = {}, {}
    shared = out / "shared"
    shared.mkdir(parents=True, exist_ok=True)
    for stem in VM.TOKENIZER_STEMS:  # the tokenizers every text model of the tree is trained with
        tpath = shared / f"{stem}.tokenizer.json"
        V.write_json(VM.tokenizer_json(VM.STEMS[stem][3])[0], tpath)
        toks[stem] = tpath
    for st, stem, module, arch, tok_json, meta, optional in jobs:
        contract, variant = VM.STEMS[stem][:2]
        home = homes.get((st, stem), VM.UNTRAINED_SET)  # the untrained set: its own folder, no links
        folder = out / home
        folder.mkdir(parents=True, exist_ok=True)
        res[f"{home}/{stem}"] = export(
            module, contract, folder / f"{stem}.onnx", vln_inputs(stem, module, arch, tok_json), variant=variant,
            meta=meta, record=a.record, optional=optional, fp16=not a.fp32, sizes=vln_sizes(stem))
    links = link_tree(out)
    print(f"export_checkpoints: {len(res)} files exported, {len(links)} links made in {out}", flush=True)
    return res, toks


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=["clip", "bert", "ddppo", "etpnav", "vln", "contracts"])
    ap.add_argument("--out", default="models/real")
    ap.add_argument("--hf", help="a local transformers model folder (clip, bert)")
    ap.add_argument("--openai", help="clip: the clip package's ViT-B-32.pt, a state dict, or an ETPNav checkpoint")
    ap.add_argument("--tokenizer", help="clip --openai: CLIP's tokenizer.json")
    ap.add_argument("--layers", type=int, default=9, help="bert: keep the first N layers (0: all)")
    ap.add_argument("--ckpt", help="checkpoint file (ddppo, etpnav); vln: the checkpoint folder (target/train/ckpt)")
    ap.add_argument("--only", nargs="+", metavar="SET[/STEM]", help="vln: export only these sets or files (e.g. shared, etpnav/planner)")
    ap.add_argument("--fp32", action="store_true", help="vln: keep float32 weights (default float16, see weights_to_float16)")
    ap.add_argument("--prefix", help="state-dict key prefix of the part to export (default: found from the known ones)")
    ap.add_argument("--etpnav", help="ETPNav checkout (its bert_config/ folder)")
    ap.add_argument("--task", choices=["r2r", "rxr"], default="r2r", help="etpnav: R2R-CE (BERT) or RxR-CE (XLM-R)")
    ap.add_argument("--num-l-layers", type=int, default=9)
    ap.add_argument("--num-pano-layers", type=int, default=2)
    ap.add_argument("--num-x-layers", type=int, default=4)
    ap.add_argument("--wp-ckpt", help="ETPNav waypoint predictor checkpoint (check_cwp_bestdist_hfov90)")
    ap.add_argument("--record", action="store_true", help="also write <model>.check.safetensors (inputs, PyTorch outputs)")
    a = ap.parse_args(argv)
    if a.what == "contracts":
        print(json.dumps({c: {"inputs": i, "outputs": o} for c, (i, o) in CONTRACTS.items()}))
        return
    torch.manual_seed(0)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        res, toks = {"clip": export_clip, "bert": export_bert, "ddppo": export_ddppo, "etpnav": export_etpnav,
                     "vln": export_vln}[a.what](a, out)
    except (T.LayoutError, ExportRefused) as e:
        fail(str(e))
    record = out / f"EXPORTED.{a.what}.json"
    runs = []
    if a.what == "vln" and record.is_file():  # --only exports accumulate: keep the other modules' entries
        old = json.loads(record.read_text())
        res = {**old.get("max_abs_diff", {}), **res}
        toks = {**old.get("tokenizers", {}), **toks}
        runs = old.get("runs", [])
    runs.append({k: str(v) for k, v in vars(a).items()})
    extra = {}
    if a.what == "vln":
        files, total = size_summary(out)
        extra = {"bytes": files, "total_bytes": total}
    record.write_text(json.dumps({
        "what": a.what, "args": runs[-1], "runs": runs, "torch": torch.__version__, "max_abs_diff": res,
        "tokenizers": {k: str(v) for k, v in toks.items()}, **extra}, indent=2))


if __name__ == "__main__":
    main()
