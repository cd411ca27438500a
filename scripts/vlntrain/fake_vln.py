#!/usr/bin/env python3
"""A stand-in for the `vln` binary's data commands, for testing train_models.py's `all` chain
without rendering anything (scripts/test_vlntrain.py):

    fake_vln.py synth --plan P --out DIR
    fake_vln.py train-data {views,waypoints,steps} ... --prefix P --out DIR

`synth` writes empty DIR/{r2r-ce,rxr-ce}/train.mcap; `train-data` writes one tiny shard
DIR/P-0000.safetensors of the kind (vlntrain.fake_data; steps with the wp_* tensors only with
--waypoint-features). Each call appends its arguments (and the models folder's files) as a
JSON line to $FAKE_VLN_LOG.
"""
import json
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import numpy as np  # noqa: E402

import models_vocab as V  # noqa: E402
from vlntrain import fake_data as FD  # noqa: E402


def opt(args, name, default=None):
    return args[args.index(name) + 1] if name in args else default


def main(argv):
    log = os.environ.get("FAKE_VLN_LOG")
    models = opt(argv, "--models")
    entry = {"argv": argv, "models_files": sorted(p.name for p in Path(models).iterdir()) if models and Path(models).is_dir() else None}
    if log:
        with open(log, "a", encoding="utf-8") as f:
            f.write(json.dumps(entry) + "\n")
    rng = np.random.default_rng(abs(hash(" ".join(argv))) % (2 ** 32))
    if argv[0] == "synth":
        out = Path(opt(argv, "--out"))
        for d in ("r2r-ce", "rxr-ce"):
            (out / d).mkdir(parents=True, exist_ok=True)
            (out / d / "train.mcap").write_bytes(b"")
        return 0
    if argv[0] != "train-data":
        print(f"fake_vln: unknown command {argv}", file=sys.stderr)
        return 2
    kind, out, prefix = argv[1], Path(opt(argv, "--out")), opt(argv, "--prefix")
    path = out / f"{prefix}-0000.safetensors"
    if kind == "views":
        FD._save(path, *FD.views_shard(rng, 6))
    elif kind == "waypoints":
        FD._save(path, *FD.waypoints_shard(rng, 24))
    elif kind == "steps":
        if not (Path(models) / "text_encoder.tokenizer.json").is_file():
            print(f"fake_vln: {models} has no text_encoder.tokenizer.json", file=sys.stderr)
            return 1
        rxr = "rxr" in prefix
        _, info = V.xlmr_tokenizer() if rxr else V.bert_tokenizer()
        specials = (0, 2, 1) if rxr else (2, 3, 0)
        FD._save(path, *FD.steps_shard(rng, 6, info["vocab_size"], specials, max_len=40 if rxr else 24,
                                       waypoint_features="--waypoint-features" in argv))
    else:
        print(f"fake_vln: unknown train-data kind {kind}", file=sys.stderr)
        return 2
    print(f"fake_vln: wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
