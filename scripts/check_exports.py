#!/usr/bin/env python3
"""Make fake checkpoints, export them as a user would, and prepare vln's agreement test.

    .venv-torch/bin/python scripts/check_exports.py --out DIR [--force]

  1. scripts/make_fake_checkpoints.py --out DIR/checkpoints --bad   (random init, published layouts)
  2. scripts/export_checkpoints.py {clip, bert, ddppo, etpnav, vln} ... --record, as separate
     processes with the command lines a user types, into DIR/models/{clip,bert,ddppo,etpnav,vln}
     (vln: the whole model tree of the trained set, scripts/vlntrain, from random-init
     checkpoints in train_models.py's layout: every file once, float16 weights, and the
     variant folders' symlinks; and, outside the tree, in DIR/models/vln/untrained, the modules
     defined but not trained, models.UNTRAINED: OVL-MAP's and monoVLN's)
     (the etpnav set also gets the depth encoder and OpenAI's CLIP from the ETPNav checkpoint,
     so it is a whole ETPNav model set from one file); --record writes
     `<model>.check.safetensors` beside every file: seeded inputs at two sizes of each symbolic
     axis and PyTorch's outputs (float64 run, and the float32 run as `torch32`)
  3. bad inputs: the exporter on the damaged checkpoints (a renamed key, a wrong shape, a
     deleted key; DD-PPO, the waypoint predictor and vln's planner) must fail listing each of
     them and write nothing
  4. refused exports: modules whose export breaks the contract (rank, dtype, a size baked in
     by tracing, a traced branch) must be refused with nothing left in the output folder
  5. DIR/report.json: the files, the exporter's messages, and the source tokenizers' ids of a
     sentence (the Rust test compares vln's tokenizer on the exported tokenizer.json with them)

tests/integration/torch_export.rs runs this and then every exported file through vln. A stamp
(hash of the scripts and the torch/transformers versions) makes a rerun with nothing changed a
no-op; --force redoes everything.
"""
import argparse
import hashlib
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import torch  # noqa: E402
from torch import nn  # noqa: E402

import export_checkpoints as E  # noqa: E402

SCRIPTS = ("check_exports.py", "export_checkpoints.py", "make_fake_checkpoints.py", "torch_layouts.py", "models_vocab.py",
           "build_models.py", "models_graph.py", "vlntrain/__init__.py", "vlntrain/nn.py", "vlntrain/models.py")
SENTENCE = "Walk past the red sofa, turn left at the coffee table and stop by the tv stand."


def stamp():
    import transformers
    h = hashlib.sha256(f"torch {torch.__version__} transformers {transformers.__version__}".encode())
    for f in SCRIPTS:
        h.update((HERE / f).read_bytes())
    return h.hexdigest()


def run(args, expect_ok=True):
    t0 = time.time()
    p = subprocess.run([sys.executable, *map(str, args)], capture_output=True, text=True)
    if expect_ok and p.returncode != 0:
        sys.exit(f"check_exports: {' '.join(map(str, args))} failed ({p.returncode}):\n{p.stdout}\n{p.stderr}")
    sys.stdout.write(p.stdout)
    return p, time.time() - t0


# -------------------------------------------------------------------------------------------
# Exports whose files break the contract: each must be refused and leave nothing behind
# -------------------------------------------------------------------------------------------
class Features(nn.Module):
    """A small stand-in image tower (N,3,224,224) -> (N,512) that the tampered variants modify."""

    def __init__(self, how):
        super().__init__()
        self.how = how
        self.proj = nn.Linear(3, 512)

    def forward(self, rgb):
        f = self.proj(rgb.mean(dim=(2, 3)))
        if self.how == "rank":
            return f.unsqueeze(-1)  # (N, 512, 1)
        if self.how == "dtype":
            return f.double()
        if self.how == "baked_size":
            return f.reshape(int(rgb.shape[0]), 512)  # a traced Python int: N fixed at 2
        if self.how == "traced_branch":
            return f if bool(rgb.shape[0] == 2) else -f  # the branch taken at the tracing size stays
        return f


def tamper_checks(out):
    out.mkdir(parents=True, exist_ok=True)
    results = []

    def images(s):
        return (torch.randn(s["N"], 3, 224, 224, generator=E.gen(s["N"])),)
    for how in ("rank", "dtype", "baked_size", "traced_branch"):
        path = out / f"{how}.onnx"
        try:
            E.export(Features(how), "clip_image", path, images)
            msg, refused = "exported", False
        except E.ExportRefused as e:
            msg, refused = str(e), True
        left = sorted(p.name for p in out.iterdir() if p.name.startswith(how + "."))
        results.append({"case": how, "refused": refused, "message": msg, "files_left": left})
        print(f"check_exports: tampered export `{how}`: {'refused' if refused else 'NOT refused'}: {msg.splitlines()[0]}")
    return results


def renamed_output_check(out):
    """The exporter's own contract check on a file whose output name is not the contract's."""
    import onnx
    out.mkdir(parents=True, exist_ok=True)
    m = Features("renamed").eval()
    path = out / "renamed_output.onnx"
    with torch.no_grad():
        torch.onnx.export(m, (torch.randn(2, 3, 224, 224),), str(path), input_names=["rgb"], output_names=["features"],
                          dynamic_axes={"rgb": {0: "N"}, "features": {0: "N"}}, opset_version=18, dynamo=False)
    problems = E.contract_problems(onnx.load(str(path)), "clip_image")
    path.unlink()
    return {"case": "renamed_output", "refused": bool(problems), "message": "; ".join(problems), "files_left": []}


def legacy_bert_names_check(bert_dir):
    """bert-base-uncased's own file names LayerNorm parameters gamma/beta under `bert.`; the
    exporter's reading of a BERT folder must accept that layout (strict check included)."""
    import transformers as tr
    state, _ = E.T.read_safetensors_or_bin(bert_dir)
    legacy = {}
    for k, v in state.items():
        if ".LayerNorm." in k:
            k = k.replace("LayerNorm.weight", "LayerNorm.gamma").replace("LayerNorm.bias", "LayerNorm.beta")
        legacy[k] = v
    assert any(k.endswith(".gamma") for k in legacy)
    bert = tr.BertModel(E.T.eager(tr.BertConfig.from_pretrained(str(bert_dir))), add_pooling_layer=False)
    ignored = E.HF_IGNORED + (lambda k: k.startswith("cls.") or k.startswith("pooler."),)
    E.T.load_strict(bert, E.bert_state(legacy), "legacy names", "transformers BertModel", ignored)
    print("check_exports: a BERT file with gamma/beta LayerNorm names loads")


# -------------------------------------------------------------------------------------------
def source_ids(kind, src):
    import tokenizers
    import transformers as tr
    if kind == "vocab":
        tok = tr.BertTokenizer.from_pretrained(str(src))
        return tok(SENTENCE)["input_ids"]
    return tokenizers.Tokenizer.from_file(str(src)).encode(SENTENCE).ids


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True)
    ap.add_argument("--force", action="store_true")
    a = ap.parse_args()
    out = Path(a.out).resolve()
    report_path = out / "report.json"
    want = stamp()
    if not a.force and report_path.is_file():
        old = json.loads(report_path.read_text())
        files = [Path(m[k]) for m in old.get("modules", []) for k in ("onnx", "check")]
        if old.get("stamp") == want and files and all(f.is_file() for f in files):
            print(f"check_exports: {out} is current")
            return
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    t_all = time.time()
    seconds = {}
    ck = out / "checkpoints"
    _, seconds["fake_checkpoints"] = run([HERE / "make_fake_checkpoints.py", "--out", ck, "--bad"])
    paths = json.loads((ck / "CHECKPOINTS.json").read_text())
    exp = HERE / "export_checkpoints.py"
    models = out / "models"
    jobs = {
        "clip": ["clip", "--hf", paths["clip_hf"], "--out", models / "clip", "--record"],
        "bert": ["bert", "--hf", paths["bert_hf"], "--layers", "9", "--out", models / "bert", "--record"],
        "ddppo": ["ddppo", "--ckpt", paths["ddppo"], "--out", models / "ddppo", "--record"],
        "etpnav": ["etpnav", "--etpnav", paths["etpnav_checkout"], "--ckpt", paths["etpnav_ckpt"],
                   "--wp-ckpt", paths["etpnav_wp"], "--out", models / "etpnav", "--record"],
        "etpnav_depth": ["ddppo", "--ckpt", paths["etpnav_ckpt"], "--out", models / "etpnav", "--record"],
        "etpnav_clip": ["clip", "--openai", paths["etpnav_ckpt"], "--tokenizer",
                        Path(paths["clip_hf"]) / "tokenizer.json", "--out", models / "etpnav", "--record"],
        "vln": ["vln", "--ckpt", paths["vln"], "--out", models / "vln", "--record"],
    }
    commands = {}
    for name, args in jobs.items():
        commands[name] = "export_checkpoints.py " + " ".join(str(x) for x in args)
        _, seconds[f"export_{name}"] = run([exp, *args])

    modules = []
    import onnx
    for f in sorted(models.rglob("*.onnx")):
        if f.is_symlink():  # the vln tree's shared files: checked where they are (and loaded through links below)
            continue
        check = f.with_name(f.stem + ".check.safetensors")
        m = onnx.load(str(f), load_external_data=False)
        meta = {p.key: p.value for p in m.metadata_props}
        fp16 = sum(1 for i in m.graph.initializer if i.data_type == onnx.TensorProto.FLOAT16)
        modules.append({"set": str(f.parent.relative_to(models)), "onnx": str(f), "check": str(check),
                        "contract": meta["vln.contract"], "bytes": f.stat().st_size, "fp16_initializers": fp16,
                        "weights": meta.get("vln.weights", "float32")})
    vln_tree = {folder: sorted(p.name for p in (models / "vln" / folder).glob("*.onnx")) for folder in E.VM.FOLDERS}

    bad = []
    for name, args, defect in (
            ("ddppo", ["ddppo", "--ckpt", paths["bad_ddppo"]], paths["defects"]["ddppo"]),
            ("waypoint", ["etpnav", "--etpnav", paths["etpnav_checkout"], "--wp-ckpt", paths["bad_waypoint"]],
             paths["defects"]["waypoint"]),
            ("vln", ["vln", "--ckpt", paths["bad_vln"], "--only", "etpnav/planner"], paths["defects"]["vln"])):
        dst = out / "bad-out" / name
        p, _ = run([exp, *args, "--out", dst], expect_ok=False)
        left = sorted(x.name for x in dst.iterdir()) if dst.exists() else []
        bad.append({"case": name, "rc": p.returncode, "stderr": p.stderr, "defect": defect, "files_left": left})
        print(f"check_exports: bad checkpoint `{name}`: exit {p.returncode}, files left: {left}")

    tamper = tamper_checks(out / "tampered") + [renamed_output_check(out / "tampered")]
    legacy_bert_names_check(paths["bert_hf"])

    toks = []
    vln_toks = out / "vln-tokenizers"
    vln_toks.mkdir()
    for m in modules:
        if m["contract"] not in ("clip_text", "text_encoder"):
            continue
        if m["set"].startswith("vln/"):
            # the synthetic tokenizers build_models.py writes, rebuilt here as their source
            stem = Path(m["onnx"]).stem
            src = vln_toks / f"{stem}.json"
            E.V.write_json(E.VM.tokenizer_json(E.VM.STEMS[stem][3])[0], src)
            kind = "json"
        elif m["set"] in ("clip", "etpnav") and m["contract"] == "clip_text":
            kind, src = "json", Path(paths["clip_hf"]) / "tokenizer.json"
        elif m["set"] == "bert":
            kind, src = "json", Path(paths["bert_hf"]) / "tokenizer.json"
        else:
            kind, src = "vocab", Path(paths["etpnav_checkout"]) / "bert_config/bert-base-uncased"
        toks.append({"onnx": m["onnx"], "contract": m["contract"], "source": str(src), "text": SENTENCE,
                     "ids": source_ids(kind, src)})

    seconds["total"] = time.time() - t_all
    import transformers
    files, _ = E.tree_sizes(models / "vln")  # the set itself, without the agreement recordings
    total = sum(files.values())
    report = {"stamp": want, "torch": torch.__version__, "transformers": transformers.__version__,
              "commands": commands, "modules": modules, "bad": bad, "tamper": tamper, "tokenizers": toks,
              "vln_tree": {"folders": vln_tree, "agents": {k: list(v) for k, v in E.VM.FOLDER_AGENTS.items()},
                           "extra": E.VM.FOLDER_EXTRA, "bytes": files, "total_bytes": total},
              "seconds": seconds}
    report_path.write_text(json.dumps(report, indent=2))
    print(f"check_exports: {len(modules)} exported files, report {report_path} ({seconds['total']:.0f} s)")
    # Only the exports above read the checkpoints' weights (2 GB of random init); vln's test reads
    # the exports and the tokenizer sources. The weights go, so CI's disk holds one copy, not two.
    freed = 0
    for f in sorted(ck.rglob("*")):
        if f.is_file() and not f.is_symlink() and f.stat().st_size > 16 << 20:
            freed += f.stat().st_size
            f.unlink()
    print(f"check_exports: removed the checkpoints' weight files ({freed / 1e9:.1f} GB)")


if __name__ == "__main__":
    main()
