#!/usr/bin/env python3
"""Rebuild train_models.py checkpoints from an exported `trained` tree, so that a fresh machine
can warm-start training from the shipped model sets (docs/training.md, "Continuing from the
shipped tree"). The training checkpoints are never committed; the exported tree is.

    PY=.venv-torch/bin/python
    $PY scripts/recover_checkpoints.py --tree models/trained --out target/train/ckpt --sets etpnav fild
    $PY scripts/train_models.py planner --ckpt target/train/ckpt --warm-start --sets etpnav ...

Each file's architecture is in its own metadata (`vln.arch`). The exporter keeps the names of
some initializers (biases, norms) and not of others (`onnx::MatMul_483`, a Linear weight stored
transposed), so names alone cannot say which parameter an initializer holds. The mapping is
found by tracing: every parameter of a fresh module of that architecture is filled with its
own value (its index, and half a unit more off its first row, so a transposed copy shows), the
module is traced exactly as export_checkpoints.py traces it, and each initializer of that trace
names the one parameter whose values it holds, as stored or transposed. The shipped file's
initializers under those names give the weights. The result is then checked, not trusted: the
rebuilt module is traced again and every initializer must equal the shipped file's, byte for
byte; anything else is an error naming the file and the initializers that differ, and nothing
is written for it.

Weights come back as the float16 values the tree stores (the exporter rounds before it writes),
so a recovered set computes what the shipped file computes, not what the lost float32
checkpoint did. Modules with BatchNorm are refused: the exporter folds it into the
convolutions, which cannot be undone uniquely (the planner sets have none; the CNN encoders do).
"""
import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

try:
    import numpy as np
    import onnx
    import torch
    from onnx import numpy_helper
    import export_checkpoints as E
    from vlntrain import models as VM
except ImportError as e:  # pragma: no cover - a clear message instead of a traceback
    sys.exit(f"recover_checkpoints: {e.name} is missing: run `bash scripts/setup.sh --torch` and use .venv-torch/bin/python")


class RecoverError(Exception):
    pass


def initializers(model):
    """name -> float32 array of every float initializer (float16 ones widened, as the Cast does),
    and of every name an Identity node gives one: the exporter keeps one copy of parameters
    with equal values (three LayerNorm biases whose outputs are summed get the same gradient and
    stay equal) and passes it on under the other names."""
    out = {}
    for init in model.graph.initializer:
        if init.data_type in (onnx.TensorProto.FLOAT, onnx.TensorProto.FLOAT16):
            out[init.name] = numpy_helper.to_array(init).astype(np.float32)
    for n in model.graph.node:
        if n.op_type == "Identity" and n.input[0] in out:
            out[n.output[0]] = out[n.input[0]]
    return out


def raw_initializers(model):
    return {i.name: (i.data_type, tuple(i.dims), numpy_helper.to_array(i).tobytes()) for i in model.graph.initializer}


def probe_value(k, shape):
    """Parameter k's probe: k + 1 on its first row, k + 1.5 elsewhere (float16-exact)."""
    v = np.full(shape, k + 1.5, np.float32)
    if len(shape) >= 1 and shape[0] > 0:
        v[0] = k + 1.0
    return v


def trace_file(module, stem, arch, tok_json, tmpdir, tag, fp16):
    contract = VM.STEMS[stem][0]
    optional = E.optional_inputs(module, contract)
    make = E.vln_inputs(stem, module, arch, tok_json)
    case = make(E.vln_sizes(stem)[0])
    m, _, _ = E.trace(module, contract, case, Path(tmpdir) / f"{stem}.{tag}.onnx", optional, fp16=fp16)
    return m


def mapping(stem, arch, tok_json, tmpdir, fp16):
    """initializer name -> (parameter name, transposed?) from a traced probe module."""
    probe = VM.build(stem, arch).eval()
    if any(isinstance(x, torch.nn.modules.batchnorm._BatchNorm) for x in probe.modules()):
        raise RecoverError(f"{stem}: has BatchNorm layers, folded into its convolutions at export; its weights cannot be recovered uniquely")
    params = dict(probe.named_parameters())
    if len(params) > 1000:
        raise RecoverError(f"{stem}: {len(params)} parameters: too many for float16-exact probe values")
    with torch.no_grad():
        for k, (name, p) in enumerate(params.items()):
            p.copy_(torch.from_numpy(probe_value(k, tuple(p.shape))))
    traced = initializers(trace_file(probe, stem, arch, tok_json, tmpdir, "probe", fp16))
    found, owner = {}, {}
    for iname, arr in traced.items():
        base = int(np.floor(arr.min())) - 1 if arr.size else -1
        if not (0 <= base < len(params)):
            continue  # a constant of the graph, not a parameter (checked by the final comparison)
        pname = list(params)[base]
        want = probe_value(base, tuple(params[pname].shape))
        if arr.shape == want.shape and np.array_equal(arr, want):
            found[iname] = (pname, False)
        elif arr.ndim == 2 and arr.shape == want.T.shape and np.array_equal(arr, want.T):
            found[iname] = (pname, True)
        else:
            continue
        if pname in owner:
            raise RecoverError(f"{stem}: parameter `{pname}` is held by two initializers ({owner[pname]}, {iname})")
        owner[pname] = iname
    missing = [p for p in params if p not in owner]
    if missing:
        raise RecoverError(f"{stem}: no initializer of the trace holds {', '.join(missing)} (folded into another constant?)")
    return found


def recover(path, stem, tmpdir):
    """(module, arch, trained meta) rebuilt from one exported file, checked byte for byte."""
    shipped = onnx.load(str(path))
    meta = {p.key: p.value for p in shipped.metadata_props}
    if meta.get("vln.contract") != VM.STEMS[stem][0]:
        raise RecoverError(f"{path}: contract {meta.get('vln.contract')!r}, `{stem}` has {VM.STEMS[stem][0]!r}")
    if "vln.arch" not in meta:
        raise RecoverError(f"{path}: no vln.arch metadata (not exported by export_checkpoints.py vln)")
    arch = json.loads(meta["vln.arch"])
    tok_kind = VM.STEMS[stem][3]
    tok_json = VM.tokenizer_json(tok_kind)[0] if tok_kind else None
    fp16 = meta.get("vln.weights", "").startswith("float16")  # as exported (export_checkpoints.py --fp32 keeps float32)
    found = mapping(stem, arch, tok_json, tmpdir, fp16)
    values = initializers(shipped)
    module = VM.build(stem, arch).eval()
    params = dict(module.named_parameters())
    with torch.no_grad():
        for iname, (pname, transposed) in found.items():
            if iname not in values:
                raise RecoverError(f"{path}: has no initializer `{iname}` (exported by another torch or exporter version?)")
            arr = values[iname].T if transposed else values[iname]
            if tuple(arr.shape) != tuple(params[pname].shape):
                raise RecoverError(f"{path}: `{iname}` is {list(arr.shape)}, parameter `{pname}` {list(params[pname].shape)}")
            params[pname].copy_(torch.from_numpy(np.ascontiguousarray(arr)))
    again = raw_initializers(trace_file(module, stem, arch, tok_json, tmpdir, "check", fp16))
    orig = raw_initializers(shipped)
    differ = sorted(n for n in set(again) | set(orig) if again.get(n) != orig.get(n))
    if differ:
        raise RecoverError(f"{path}: the rebuilt module does not trace to the same weights: {len(differ)} initializers "
                           f"differ ({', '.join(differ[:6])}{' ...' if len(differ) > 6 else ''})")
    trained = json.loads(meta.get("vln.trained", "{}"))
    return module, arch, trained


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tree", default="models/trained", help="the exported tree (models/trained)")
    ap.add_argument("--out", required=True, help="checkpoint folder to write (<out>/<set>/<stem>.pt)")
    ap.add_argument("--sets", nargs="+", default=["etpnav", "fild"], choices=sorted(VM.PLANNER_SETS),
                    help="planner sets to rebuild (default: etpnav fild)")
    a = ap.parse_args(argv)
    tree, out = Path(a.tree), Path(a.out)
    homes = VM.file_homes()
    jobs = []
    for st in a.sets:
        for stem in VM.PLANNER_SETS[st]:
            path = tree / homes[(st, stem)] / f"{stem}.onnx"
            if not path.is_file():
                sys.exit(f"recover_checkpoints: {path}: missing (the tree lacks set `{st}`'s `{stem}`)")
            jobs.append((st, stem, path))
    done = []
    with tempfile.TemporaryDirectory() as tmp:
        try:
            for st, stem, path in jobs:  # every file is rebuilt and checked before anything is written
                module, arch, trained = recover(path, stem, tmp)
                digest = hashlib.sha256(path.read_bytes()).hexdigest()
                done.append((st, stem, path, module, arch, {**trained, "recovered_from": str(path), "recovered_sha256": digest}))
        except RecoverError as e:
            sys.exit(f"recover_checkpoints: {e}")
    for st, stem, path, module, arch, meta in done:
        dst = out / st / f"{stem}.pt"
        VM.save_ckpt(dst, stem, arch, module, meta)
        print(f"recover_checkpoints: {path} -> {dst} ({VM.parameters(module):,} parameters; every initializer re-traces "
              f"byte for byte)", flush=True)


if __name__ == "__main__":
    main()
