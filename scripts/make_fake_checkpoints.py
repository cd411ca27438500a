#!/usr/bin/env python3
"""Write seeded random-init checkpoints in the published file layouts that export_checkpoints.py reads.

    .venv-torch/bin/python scripts/make_fake_checkpoints.py --out DIR [--seed 0] [--bad]

None of these has trained weights (nothing can be downloaded here): they have the published
files' structure, key names and shapes, so the exporter runs on them exactly as on real ones.

  DIR/hf/clip-vit-base-patch32/   transformers save_pretrained of CLIPModel (ViT-B/32 config),
                                  config.json, model.safetensors, tokenizer.json
  DIR/hf/bert-base-uncased/       save_pretrained of BertForPreTraining (bert.* and the cls.*
                                  pre-training heads, as the published file), config.json,
                                  model.safetensors, vocab.txt, tokenizer.json
  DIR/ddppo-models/gibson-2plus-resnet50.pth
                                  {"state_dict": actor_critic.net.visual_encoder.* + the policy's
                                  other parts (representative shapes), "config": a pickled config
                                  object whose class is not importable at load time, as habitat's}
  DIR/etpnav/bert_config/bert-base-uncased/{config.json, vocab.txt}   (as in the ETPNav checkout)
  DIR/etpnav/data/logs/checkpoints/ckpt.iter12000.pth
                                  ETPNav's save_checkpoint dict: {"state_dict": net.vln_bert.* +
                                  net.depth_encoder.visual_encoder.* + net.rgb_encoder.model.*
                                  (OpenAI CLIP layout, fp16 but LayerNorms: the fake HF CLIP's
                                  weights), "config", "optim_state", "iteration"}
  DIR/etpnav/data/wp_pred/check_cwp_bestdist_hfov90
                                  {"predictor": {"state_dict": BinaryDistPredictor_TRM}}
  DIR/vln/<set>/<stem>.pt         scripts/train_models.py's checkpoints (vlntrain/1) of every file of
                                  vln's own model tree (scripts/vlntrain/models.py SETS, default
                                  widths), random init with BatchNorm statistics and LayerNorm affines
                                  moved off their defaults, so the export check sees every parameter;
                                  DIR/vln/untrained/<stem>.pt: the same for models.UNTRAINED (OVL-MAP's
                                  and monoVLN's modules, defined but never trained)

Tokenizers are the synthetic world's (scripts/models_vocab.py) padded to the published vocabulary
sizes: WordPiece to 30522 with [unused*] entries, CLIP's BPE to 49408 with the start/end tokens
at 49406/49407 as in CLIP. --bad also writes DIR/bad/*: DD-PPO and waypoint checkpoints with one
key renamed, one tensor of a wrong shape and one key deleted, and vln's own planner
checkpoint (bad/vln/etpnav/planner.pt) with the same three defects.
"""
import argparse
import json
import sys
import types
from pathlib import Path

import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import models_vocab as V  # noqa: E402
import torch_layouts as T  # noqa: E402

CLIP_VOCAB, BERT_VOCAB = 49408, 30522


def seeded(seed, make):
    torch.manual_seed(seed)
    return make()


# -------------------------------------------------------------------------------------------
def bert_vocab():
    tok, _ = V.bert_tokenizer()
    vocab = dict(tok["model"]["vocab"])
    i = 0
    while len(vocab) < BERT_VOCAB:
        vocab.setdefault(f"[unused{i}]", len(vocab))
        i += 1
    tok["model"]["vocab"] = vocab
    return tok, [t for t, _ in sorted(vocab.items(), key=lambda kv: kv[1])]


def clip_tokenizer():
    tok, _ = V.clip_tokenizer()
    sot, eot = "<|startoftext|>", "<|endoftext|>"
    vocab = {t: i for t, i in tok["model"]["vocab"].items() if t not in (sot, eot)}
    i = 0
    while len(vocab) < CLIP_VOCAB - 2:
        vocab.setdefault(f"<|unused{i}|>", len(vocab))
        i += 1
    vocab[sot], vocab[eot] = CLIP_VOCAB - 2, CLIP_VOCAB - 1
    tok["model"]["vocab"] = vocab
    tok["added_tokens"] = [V._added(vocab[sot], sot), V._added(vocab[eot], eot)]
    tok["post_processor"] = V._template(sot, eot, vocab[sot], vocab[eot])
    return tok


def write_hf(out, seed):
    import transformers as tr
    clip_dir = out / "hf/clip-vit-base-patch32"
    clip = seeded(seed, lambda: tr.CLIPModel(T.clip_config()))
    clip.save_pretrained(str(clip_dir))
    V.write_json(clip_tokenizer(), clip_dir / "tokenizer.json")
    bert_dir = out / "hf/bert-base-uncased"
    bert = seeded(seed + 1, lambda: tr.BertForPreTraining(T.bert_config()))
    bert.save_pretrained(str(bert_dir))
    tok, words = bert_vocab()
    V.write_json(tok, bert_dir / "tokenizer.json")
    (bert_dir / "vocab.txt").write_text("\n".join(words) + "\n", encoding="utf-8")
    (bert_dir / "tokenizer_config.json").write_text(json.dumps({"do_lower_case": True, "tokenizer_class": "BertTokenizer"}))
    return {"clip_hf": str(clip_dir), "bert_hf": str(bert_dir)}


# -------------------------------------------------------------------------------------------
def unimportable_config(values):
    """A config object pickled under habitat's class path, which the exporter's process cannot
    import (as a real DD-PPO/ETPNav checkpoint's habitat Config without habitat installed)."""
    mod = types.ModuleType("habitat.config")
    cls = type("Config", (dict,), {"__module__": "habitat.config"})
    mod.Config = cls
    sys.modules.setdefault("habitat", types.ModuleType("habitat"))
    sys.modules["habitat.config"] = mod
    c = cls(values)
    c.__dict__["__immutable__"] = True
    return c


def ddppo_policy_state(enc_state):
    """PointNavResNetPolicy's state dict: the visual encoder plus its other parts (LSTM state
    encoder, goal/action embeddings, visual_fc, action head, critic) with representative shapes;
    VLN-CE and the exporter keep only actor_critic.net.visual_encoder.*."""
    g = torch.Generator().manual_seed(7)
    sd = {f"actor_critic.net.visual_encoder.{k}": v for k, v in enc_state.items()}
    extra = {
        "actor_critic.net.prev_action_embedding.weight": (5, 32),
        "actor_critic.net.tgt_embeding.weight": (32, 3),
        "actor_critic.net.tgt_embeding.bias": (32,),
        "actor_critic.net.visual_fc.1.weight": (512, 2048),
        "actor_critic.net.visual_fc.1.bias": (512,),
        "actor_critic.net.state_encoder.rnn.weight_ih_l0": (2048, 576),
        "actor_critic.net.state_encoder.rnn.weight_hh_l0": (2048, 512),
        "actor_critic.net.state_encoder.rnn.bias_ih_l0": (2048,),
        "actor_critic.net.state_encoder.rnn.bias_hh_l0": (2048,),
        "actor_critic.action_distribution.linear.weight": (4, 512),
        "actor_critic.action_distribution.linear.bias": (4,),
        "actor_critic.critic.fc.weight": (1, 512),
        "actor_critic.critic.fc.bias": (1,),
    }
    for k, s in extra.items():
        sd[k] = torch.randn(s, generator=g) * 0.02
    return sd


def write_ddppo(out, seed):
    enc = seeded(seed + 2, T.DdppoDepthEncoder)
    path = out / "ddppo-models/gibson-2plus-resnet50.pth"
    path.parent.mkdir(parents=True, exist_ok=True)
    cfg = unimportable_config({"RL": {"DDPPO": {"backbone": "resnet50", "rnn_type": "LSTM"}}})
    torch.save({"state_dict": ddppo_policy_state(enc.state_dict()), "config": cfg}, str(path))
    return {"ddppo": str(path)}


def write_etpnav(out, seed):
    root = out / "etpnav"
    cfg_dir = root / "bert_config/bert-base-uncased"
    cfg_dir.mkdir(parents=True, exist_ok=True)
    bert_json = {k: v for k, v in T.bert_config().to_dict().items() if k in (
        "architectures", "attention_probs_dropout_prob", "hidden_act", "hidden_dropout_prob", "hidden_size",
        "initializer_range", "intermediate_size", "layer_norm_eps", "max_position_embeddings", "model_type",
        "num_attention_heads", "num_hidden_layers", "pad_token_id", "position_embedding_type", "type_vocab_size",
        "vocab_size")}
    (cfg_dir / "config.json").write_text(json.dumps(bert_json, indent=2))
    _, words = bert_vocab()
    (cfg_dir / "vocab.txt").write_text("\n".join(words) + "\n", encoding="utf-8")
    vln_bert = seeded(seed + 3, lambda: T.EtpVlnBert(T.EtpConfig(bert_json)))
    depth = seeded(seed + 4, T.DdppoDepthEncoder)
    sd = {f"net.vln_bert.{k}": v for k, v in vln_bert.state_dict().items()}
    sd.update({f"net.depth_encoder.visual_encoder.{k}": v for k, v in depth.state_dict().items()})
    # ETPNav's CLIPEncoder: the clip package's ViT-B/32, fp16 but for its LayerNorms as clip.load
    # leaves it on a GPU; here the weights of the fake transformers CLIP, in OpenAI's layout
    clip = seeded(seed, lambda: __import__("transformers").CLIPModel(T.clip_config()))
    for k, v in T.hf_to_openai_clip(clip.state_dict()).items():
        sd[f"net.rgb_encoder.model.{k}"] = v if (".ln_" in k or k.startswith("ln_")) else v.half()
    ckpt = root / "data/logs/checkpoints/ckpt.iter12000.pth"
    ckpt.parent.mkdir(parents=True, exist_ok=True)
    cfg = unimportable_config({"MODEL": {"task_type": "r2r", "use_depth_embedding": True, "use_sprels": True}})
    torch.save({"state_dict": sd, "config": cfg, "optim_state": {}, "iteration": 12000}, str(ckpt))
    wp = seeded(seed + 6, T.TrmWaypointPredictor)
    wp_path = root / "data/wp_pred/check_cwp_bestdist_hfov90"
    wp_path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"predictor": {"state_dict": wp.state_dict()}}, str(wp_path))
    return {"etpnav_checkout": str(root), "etpnav_ckpt": str(ckpt), "etpnav_wp": str(wp_path)}


def write_vln(out, seed):
    """vln's own modules as train_models.py saves them, random init (nothing is trained here)."""
    from vlntrain import models as VM
    d = out / "vln"
    # every file of the model tree, each set its own, and the defined-but-untrained modules
    # (models.UNTRAINED, in DIR/vln/untrained/: the exporter writes them outside the tree)
    targets = list(VM.file_homes()) + [(VM.UNTRAINED_SET, s) for s in VM.UNTRAINED]
    for i, (st, stem) in enumerate(targets):
        arch = VM.arch_for(stem)
        m = seeded(seed + 100 + i, lambda: VM.build(stem, arch))
        g = torch.Generator().manual_seed(seed + 200 + i)
        with torch.no_grad():
            for name, t in m.state_dict().items():
                # BatchNorm running statistics and LayerNorm/BatchNorm affines start at 0/1: move
                # them, so an export that dropped one would differ from PyTorch
                if name.endswith(("running_mean", "bias")) and t.is_floating_point() and t.abs().sum() == 0:
                    t.add_(torch.randn(t.shape, generator=g) * 0.05)
                elif name.endswith("running_var"):
                    t.mul_(torch.rand(t.shape, generator=g) + 0.5)
                elif name.endswith("weight") and t.dim() == 1 and t.is_floating_point():
                    t.mul_(1 + torch.randn(t.shape, generator=g) * 0.05)
        VM.save_ckpt(d / st / f"{stem}.pt", stem, arch, m, meta={"random_init": True, "seed": seed + 100 + i})
    return {"vln": str(d)}


# -------------------------------------------------------------------------------------------
DEFECTS = {
    # (key renamed: from -> to, key given a wrong shape, key deleted), relative to the layout
    "ddppo": ("backbone.layer2.0.convs.3.weight", "backbone.layer2.0.convs.3.weights",
              "compression.1.weight", "backbone.conv1.1.bias"),
    "waypoint": ("vis_classifier.2.weight", "vis_classifier.2.weights",
                 "visual_fc_depth.1.bias", "waypoint_TRM.bert.encoder.layer.1.output.LayerNorm.bias"),
    "vln": ("layers.0.cross.q.weight", "layers.0.cross.q.weights", "step.weight", "head.0.bias"),
}


def damage(sd, prefix, defect):
    old, new, reshaped, deleted = defect
    sd = dict(sd)
    sd[prefix + new] = sd.pop(prefix + old)
    sd[prefix + reshaped] = sd[prefix + reshaped][:-1].clone()
    del sd[prefix + deleted]
    return sd


def write_bad(out, paths):
    bad = out / "bad"
    bad.mkdir(parents=True, exist_ok=True)
    d = T.torch_load(paths["ddppo"])
    d = {"state_dict": damage(d["state_dict"], "actor_critic.net.visual_encoder.", DEFECTS["ddppo"])}
    torch.save(d, str(bad / "ddppo-defects.pth"))
    w = T.torch_load(paths["etpnav_wp"])
    w = {"predictor": {"state_dict": damage(w["predictor"]["state_dict"], "", DEFECTS["waypoint"])}}
    torch.save(w, str(bad / "waypoint-defects"))
    # vln's own planner checkpoint (train_models.py's layout) with the same three defects
    from vlntrain import models as VM
    ck = torch.load(str(Path(paths["vln"]) / "etpnav" / "planner.pt"), map_location="cpu", weights_only=True)
    ck["state_dict"] = damage(ck["state_dict"], "", DEFECTS["vln"])
    (bad / "vln" / "etpnav").mkdir(parents=True, exist_ok=True)
    torch.save(ck, str(bad / "vln" / "etpnav" / "planner.pt"))
    assert VM.read_ckpt(bad / "vln" / "etpnav" / "planner.pt")["stem"] == "planner"
    return {"bad_ddppo": str(bad / "ddppo-defects.pth"), "bad_waypoint": str(bad / "waypoint-defects"),
            "bad_vln": str(bad / "vln"),
            "defects": {k: dict(zip(("renamed_from", "renamed_to", "misshaped", "deleted"), v)) for k, v in DEFECTS.items()}}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--bad", action="store_true", help="also write DIR/bad/* (damaged checkpoints)")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    for step in (write_hf, write_ddppo, write_etpnav, write_vln):
        paths.update(step(out, a.seed))
        print(f"make_fake_checkpoints: {step.__name__[6:]} written", flush=True)
    if a.bad:
        paths.update(write_bad(out, paths))
    (out / "CHECKPOINTS.json").write_text(json.dumps(paths, indent=2))
    print(f"make_fake_checkpoints: {out} (random init, published layouts; see CHECKPOINTS.json)")


if __name__ == "__main__":
    main()
