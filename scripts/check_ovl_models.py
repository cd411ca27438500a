#!/usr/bin/env python3
"""Run OVL-MAP's built models (lseg_image, ovl_waypoint*, pointgoal_policy, ovl_velocity) in
onnxruntime against the contracts of src/agents/ovlmap/contracts.rs and src/agents/control/contracts.rs
(the point-goal policy), read from the Rust text itself.

    python scripts/check_ovl_models.py DIR [DIR ...]      (DIR = a build_models.py size folder)

Per file: the declared inputs and outputs are the contract's (names, dtypes, ranks, fixed sizes,
every symbolic axis a named dynamic one; optional inputs may be absent, nothing else may be added),
`vln.contract` names the contract, a recurrent model states `vln.state_size`; then two calls with
different sizes of every input symbol (B/N 2 and 3, G 5 and 8, T 7 and 12; S from vln.state_size)
on seeded random inputs must give finite outputs of the contract's shapes, with H and W the same
in both calls; in tiny and reference files every input must change some output. Synthetic folders also get behaviour checks of the hand-set rules (docs/models.md).
Exit 1 on any failure.
"""
import json
import re
import sys
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort

ROOT = Path(__file__).resolve().parent.parent
CONTRACTS_RS = [ROOT / "src/agents/ovlmap/contracts.rs", ROOT / "src/agents/control/contracts.rs"]
STEMS = {"lseg_image": "lseg_image", "ovl_waypoint": "ovl_waypoint", "ovl_waypoint_no_attention": "ovl_waypoint",
         "ovl_waypoint_rgbd": "ovl_waypoint", "pointgoal_policy": "pointgoal_policy", "ovl_velocity": "ovl_velocity"}
RECURRENT = {"ovl_waypoint", "pointgoal_policy", "ovl_velocity"}
CALLS = [{"N": 2, "B": 2, "G": 5, "T": 7}, {"N": 3, "B": 3, "G": 8, "T": 12}]
SPEC = re.compile(r'(t|TensorSpec::optional)\("(\w+)", (F32|I64), &\[([^\]]*)\]\)')
DIM = re.compile(r'(F|S)\((?:"(\w+)"|(\d+))\)')


def parse_contracts(text):
    """{name: {"inputs": [(name, dtype, dims, optional)], "outputs": [...]}} from contracts.rs."""
    out = {}
    for block in text.split("pub const ")[1:]:
        m = re.search(r'name: "(\w+)"', block)
        if not m:
            continue
        ins, outs = block.split("outputs:")[0], block.split("outputs:")[1].split("preprocessing:")[0]
        def specs(s):
            return [(n, dt.lower(), [int(v) if v else sym for _, sym, v in DIM.findall(dims)], kind != "t")
                    for kind, n, dt, dims in SPEC.findall(s)]
        out[m.group(1)] = {"inputs": specs(ins.split("inputs:")[1]), "outputs": specs(outs)}
    return out


def declared(vi):
    t = vi.type.tensor_type
    dims = [d.dim_param if d.HasField("dim_param") else (d.dim_value if d.HasField("dim_value") else None)
            for d in t.shape.dim]
    return ("f32" if t.elem_type == onnx.TensorProto.FLOAT else "i64" if t.elem_type == onnx.TensorProto.INT64 else t.elem_type), dims


def static_problems(model, contract, c):
    p = []
    meta = {x.key: x.value for x in model.metadata_props}
    if meta.get("vln.contract") != contract:
        p.append(f"vln.contract {meta.get('vln.contract')!r}, expected {contract!r}")
    if contract in RECURRENT and not meta.get("vln.state_size", "").isdigit():
        p.append("no integer vln.state_size")
    inits = {i.name for i in model.graph.initializer}
    for kind, specs, have in (("input", c["inputs"], {v.name: v for v in model.graph.input if v.name not in inits}),
                              ("output", c["outputs"], {v.name: v for v in model.graph.output})):
        names = {s[0] for s in specs}
        for extra in sorted(set(have) - names):
            p.append(f"{kind} `{extra}` is not in the contract")
        for name, dtype, dims, optional in specs:
            if name not in have:
                if not optional:
                    p.append(f"{kind} `{name}` missing")
                continue
            got_t, got = declared(have[name])
            if got_t != dtype:
                p.append(f"{kind} `{name}`: dtype {got_t}, contract {dtype}")
            if len(got) != len(dims) or any(w != d for w, d in zip(dims, got)):
                p.append(f"{kind} `{name}`: declared {got}, contract {dims}")
    return p, meta


def make_inputs(sess, c, sizes, rng):
    spec = {s[0]: s for s in c["inputs"]}
    feeds = {}
    for i in sess.get_inputs():
        _, dtype, dims, _ = spec[i.name]
        shape = [d if isinstance(d, int) else sizes[d] for d in dims]
        n = i.name
        if n == "rgb":
            v = rng.uniform(-1, 1, shape)
        elif n == "depth":
            v = rng.uniform(0, 1, shape)
        elif n in ("pointgoal", "subgoal"):
            v = np.stack([rng.uniform(0, 5, shape[0]), rng.uniform(-np.pi, np.pi, shape[0])], 1)
        elif n == "depth_features":
            v = rng.uniform(0, 1, shape)
        elif n == "txt_masks":  # later rows padded, never empty
            v = np.array([[1 if j < max(1, shape[1] - b) else 0 for j in range(shape[1])] for b in range(shape[0])])
        elif n == "map_mask":
            v = rng.integers(0, 2, shape)
        elif n == "prev_action":
            v = rng.integers(0, 5, shape)
        else:
            v = rng.standard_normal(shape)
        feeds[n] = v.astype(np.float32 if dtype == "f32" else np.int64)
    return feeds


def check_file(path, contracts):
    stem = path.stem
    contract = STEMS[stem]
    c = contracts[contract]
    model = onnx.load(str(path))
    problems, meta = static_problems(model, contract, c)
    if problems:
        return problems, None
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(7)
    hw, shapes = None, []
    for sizes in CALLS:
        sizes = dict(sizes, S=int(meta.get("vln.state_size", 0) or 0))
        feeds = make_inputs(sess, c, sizes, rng)
        outs = sess.run(None, feeds)
        got = {o.name: v for o, v in zip(sess.get_outputs(), outs)}
        for name, _, dims, _ in c["outputs"]:
            v = got[name]
            if v.dtype != np.float32:
                problems.append(f"{name}: dtype {v.dtype}")
            if not np.all(np.isfinite(v)):
                problems.append(f"{name}: not finite at sizes {sizes}")
            if v.ndim != len(dims):
                problems.append(f"{name}: rank {v.ndim}, contract {len(dims)}")
                continue
            for d, n in zip(dims, v.shape):
                if isinstance(d, int) and d != n or d in sizes and sizes[d] != n:
                    problems.append(f"{name}: shape {v.shape}, contract {dims} at {sizes}")
                    break
            if "H" in dims:
                this = tuple(v.shape[dims.index(a)] for a in ("H", "W"))
                if hw is not None and hw != this:
                    problems.append(f"{name}: H x W {this} after {hw}")
                hw = this
        shapes.append({k: list(v.shape) for k, v in got.items()})
    if meta.get("vln.size") != "synthetic":
        # a real-architecture stand-in reads every input: redrawing one changes some output
        base = sess.run(None, feeds)
        for name in feeds:
            alt = make_inputs(sess, c, sizes, np.random.default_rng(99))[name]
            if name == "txt_masks":  # drawn as a fixed pattern: keep only the first token instead
                alt = np.zeros_like(alt)
                alt[:, 0] = 1
            other = dict(feeds, **{name: alt})
            if all(np.array_equal(a, b) for a, b in zip(base, sess.run(None, other))):
                problems.append(f"input `{name}` changes no output")
    return problems, dict(meta=meta, shapes=shapes, hw=hw)


# ------------------------------------------------------------------------------------------
# behaviour of the synthetic stand-ins (what docs/models.md says they compute)
# ------------------------------------------------------------------------------------------
def run(d, stem, **feeds):
    sess = ort.InferenceSession(str(d / f"{stem}.onnx"), providers=["CPUExecutionProvider"])
    names = [i.name for i in sess.get_inputs()]
    return dict(zip([o.name for o in sess.get_outputs()], sess.run(None, {n: feeds[n] for n in names})))


def clip_ids(d, text):
    tok = json.loads((d / "clip_text.tokenizer.json").read_text())
    voc = tok["model"]["vocab"]
    ids = [len(voc) - 2] + [voc[w + "</w>"] for w in text.split()] + [len(voc) - 1]
    specials = {t["content"]: t["id"] for t in tok["added_tokens"]}
    ids[0], ids[-1] = specials["<|startoftext|>"], specials["<|endoftext|>"]
    return np.array([ids + [0] * (77 - len(ids))], np.int64)


def bert_embeds(d, text):
    tok = json.loads((d / "text_encoder.tokenizer.json").read_text())
    voc = tok["model"]["vocab"]
    ids = np.array([[voc["[CLS]"]] + [voc[w] for w in text.split()] + [voc["[SEP]"]]], np.int64)
    mask = np.ones_like(ids)
    return run(d, "text_encoder", input_ids=ids, attention_mask=mask)["text_embeds"], mask


def palette_image(d, name, norm=0.5):
    rgb = {e["name"]: e["rgb"] for e in json.loads((d / "palette.json").read_text())["entries"]}[name]
    img = np.ones((1, 3, 224, 224), np.float32) * np.array(rgb, np.float32).reshape(1, 3, 1, 1)
    return img


def behaviour(d):
    """Checks of the synthetic rules; returns a list of (check, ok, detail)."""
    res = []
    # lseg_image: pixels showing red score high against clip_text("red"), grey ones do not
    img = palette_image(d, "grey")
    img[:, :, :, :112] = palette_image(d, "red")[:, :, :, :112]  # left half red
    pe = run(d, "lseg_image", rgb=(img - 0.5) / 0.5)["pixel_embeddings"][0]  # (512,56,56)
    t = run(d, "clip_text", input_ids=clip_ids(d, "red"))["text_features"][0]
    cos = np.einsum("chw,c->hw", pe, t) / np.linalg.norm(t)
    res.append(("lseg: cos(pixel, clip_text('red')) left half > 0.9, right half < 0.1",
                cos[:, :27].min() > 0.9 and cos[:, 29:].max() < 0.1, f"{cos[:, :27].min():.3f} / {cos[:, 29:].max():.3f}"))
    # ovl_waypoint: a sofa seen ahead-left pulls the waypoint there; nothing named -> free space
    G = 9
    sofa = run(d, "lseg_image", rgb=(palette_image(d, "sofa") - 0.5) / 0.5)["pixel_embeddings"][0, :, 0, 0]
    wall = run(d, "lseg_image", rgb=(palette_image(d, "white") - 0.5) / 0.5)["pixel_embeddings"][0, :, 0, 0]
    mf = np.tile(wall, (1, G, G, 1)).astype(np.float32)
    mf[0, 1, 2] = sofa  # row 1 (3 cells ahead), column 2 (2 cells left)
    mm = np.ones((1, G, G), np.int64)
    txt, tmask = bert_embeds(d, "walk to the sofa")
    free = np.ones((1, 128, 4, 4), np.float32)  # everything free beyond 10 m
    base = dict(map_features=mf, map_mask=mm, txt_embeds=txt, txt_masks=tmask,
                rgb_features=np.zeros((1, 512), np.float32), depth_features=free,
                h=np.full((1, 1), 5.0, np.float32), c=np.zeros((1, 1), np.float32))
    o = run(d, "ovl_waypoint", **base)
    wp = o["waypoint"][0]
    want = np.array([3 + 0.25, 2.0]) / np.linalg.norm([3.25, 2.0]) * 2
    res.append(("ovl_waypoint: toward the sofa cell (3 ahead, 2 left) at 2 m", np.allclose(wp, want, atol=1e-4), f"{wp}"))
    res.append(("ovl_waypoint: no stop far from the sofa", o["stop_logit"][0, 0] < 0, f"{o['stop_logit'][0, 0]:.2f}"))
    res.append(("ovl_waypoint: h_out = h + 1 (step count)", o["h_out"][0, 0] == 6.0, f"{o['h_out'][0, 0]}"))
    near = dict(base, map_features=mf.copy())
    near["map_features"][0, 4, 3] = sofa  # next to the agent (centre 4,4)
    o2 = run(d, "ovl_waypoint", **near)
    res.append(("ovl_waypoint: stop next to the sofa", o2["stop_logit"][0, 0] > 0, f"{o2['stop_logit'][0, 0]:.2f}"))
    o3 = run(d, "ovl_waypoint", **dict(near, h=np.zeros((1, 1), np.float32)))
    res.append(("ovl_waypoint: no stop in the first step", o3["stop_logit"][0, 0] < 0, f"{o3['stop_logit'][0, 0]:.2f}"))
    unseen = dict(base, map_features=np.tile(wall, (1, G, G, 1)).astype(np.float32))
    o4 = run(d, "ovl_waypoint", **unseen)
    res.append(("ovl_waypoint: nothing named seen, open space -> 2 m ahead", np.allclose(o4["waypoint"][0], [2, 0], atol=1e-3),
                f"{o4['waypoint'][0]}"))
    wall_d = free.copy()
    wall_d[:, 13:] = 0.0  # normalised depth ~ 13/128: a wall ~1 m ahead everywhere
    o5 = run(d, "ovl_waypoint_rgbd", **dict(base, depth_features=wall_d))
    res.append(("ovl_waypoint_rgbd: wall at ~1 m -> forward ~0.5 m", abs(o5["waypoint"][0, 0] - (13 * 10 / 128 - 0.5)) < 1e-3,
                f"{o5['waypoint'][0]}"))
    # pointgoal_policy: the thresholds
    cases = [((0.1, 0.0), 0), ((2.0, 0.0), 1), ((2.0, np.deg2rad(10)), 2), ((2.0, np.deg2rad(-10)), 3), ((2.0, np.deg2rad(7)), 1)]
    pg = np.array([c for c, _ in cases], np.float32)
    o = run(d, "pointgoal_policy", depth=np.zeros((5, 256, 256, 1), np.float32), pointgoal=pg,
            prev_action=np.zeros(5, np.int64), rnn_state=np.zeros((5, 1), np.float32))
    got = o["logits"].argmax(1).tolist()
    res.append(("pointgoal_policy: STOP/FORWARD/LEFT/RIGHT/FORWARD", got == [a for _, a in cases], f"{got}"))
    # ovl_velocity: proportional controller
    sg = np.array([[3.0, 0.0], [3.0, 1.0], [3.0, -1.0], [0.1, 0.0]], np.float32)
    o = run(d, "ovl_velocity", rgb_features=np.zeros((4, 512), np.float32), depth_features=free.repeat(4, 0),
            subgoal=sg, prev_velocity=np.zeros((4, 2), np.float32), h=np.zeros((4, 1), np.float32), c=np.zeros((4, 1), np.float32))
    v, s = o["velocity"], o["stop_prob"][:, 0]
    ok = v[0, 0] > 0.9 and abs(v[0, 1] - 0.5) < 1e-6 and v[1, 1] > 0.9 and v[2, 1] < 0.1 and v[1, 0] < 0.1 and s[3] > 0.9 and s[0] < 0.01
    res.append(("ovl_velocity: ahead fast/no turn, left/right turn slow, stop near", bool(ok), f"v={v.round(3).tolist()} stop={s.round(3).tolist()}"))
    return res


def main():
    dirs = [Path(a) for a in sys.argv[1:]]
    if not dirs:
        sys.exit(__doc__)
    contracts = parse_contracts("".join(p.read_text() for p in CONTRACTS_RS))
    assert set(contracts) == set(STEMS.values()), contracts.keys()
    bad = 0
    for d in dirs:
        for stem in STEMS:
            f = d / f"{stem}.onnx"
            if not f.exists():
                print(f"FAIL {f}: missing")
                bad += 1
                continue
            problems, info = check_file(f, contracts)
            if problems:
                bad += 1
                print(f"FAIL {f}: " + "; ".join(problems))
                continue
            m = info["meta"]
            extra = f" S={m['vln.state_size']}" if "vln.state_size" in m else ""
            extra += f" HxW={info['hw'][0]}x{info['hw'][1]}" if info["hw"] else ""
            outs = " ".join(f"{k}{tuple(v)}->{tuple(info['shapes'][1][k])}" for k, v in info["shapes"][0].items())
            print(f"ok   {f} [{m['vln.size']}, {m['vln.variant']}, {int(m['vln.parameters']):,} params,"
                  f" {f.stat().st_size:,} B{extra}] {outs}")
        if (d / "clip_text.onnx").exists() and d.name == "synthetic":
            for name, ok, detail in behaviour(d):
                bad += not ok
                print(f"{'ok  ' if ok else 'FAIL'} {d}: {name}: {detail}")
    print(f"check_ovl_models: {'all ok' if not bad else f'{bad} failed'}")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
