#!/usr/bin/env python3
"""Train vln's `trained` model set on the synthetic training data (docs/training.md) and export it.

    PY=.venv-torch/bin/python        # bash scripts/setup.sh --torch
    $PY scripts/train_models.py encoders     # views shards -> clip_image, clip_text, dinov2,
                                             #   semantic_encoder, depth_encoder, landmark_scorer
    $PY scripts/train_models.py waypoints    # waypoint shards -> waypoint_predictor,
                                             #   fild_waypoint_predictor (+ _rgbd)
    $PY scripts/train_models.py planner      # step shards -> text_encoder(_rxr), panorama_encoder,
                                             #   planner, fild_planner, mvtopo_fusion*, mvtopo_panorama_encoder
    $PY scripts/train_models.py export       # every checkpoint -> models/trained
    $PY scripts/train_models.py all          # the three stages in order, each exported when done
    $PY scripts/train_models.py all --smoke  # the whole chain on tiny fake shards in seconds

Each stage reads target/train/<kind>/ (docs/training.md), writes target/train/ckpt/<stem>.pt (the
checkpoint chosen on held-out data: the last views / waypoint shard for the encoders and the
waypoint predictors, the r2r-ce-val_seen (and any other val_seen) step shards' teacher-forced
accuracy for the planners; never val_unseen) and target/train/ckpt/last/<stem>.pt, logs every
loss to target/train/logs/<stage>.jsonl, plots docs/training/<stage>.png, adds its wall times
to target/train/logs/times.json, and exports its modules with
`export_checkpoints.py vln --ckpt target/train/ckpt --out models/trained --only ...` (the vln
side records the next stage's data with them; the encoders stage also writes the R2R / RxR
tokenizer.json files there, which the step shards' instr_ids need). The encoders are frozen
after their stage.

--budget NAME=STEPS sets optimiser steps (names: clip, dinov2, semantic_encoder, depth_encoder,
landmark_scorer, landmark_panoramas, waypoints, planner). --data-cmd KIND=CMD runs CMD (a shell
command, `{round}` replaced by the DAgger round for KIND=steps) when a stage's shards are missing;
--dagger N (with `all` or `planner`) trains the planners after each of the rounds 0..N-1.
"""
import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

try:
    import torch  # noqa: F401
    from vlntrain import data as D
    from vlntrain import models as M
    from vlntrain import train as TR
except ImportError as e:  # pragma: no cover
    sys.exit(f"train_models: {e.name} is missing: run `bash scripts/setup.sh --torch` and use .venv-torch/bin/python")

SHARD_DIRS = {"encoders": "views", "waypoints": "waypoints", "planner": "steps"}


def have_data(stage, root, rnd=None):
    if stage == "planner":
        by = D.step_shards(root) if (root / "steps").is_dir() else {}
        if rnd is None:
            return bool(by)
        return any(rnd in rounds for d, rounds in by.items() if "train" in d)
    return bool((D.views_shards if stage == "encoders" else D.waypoint_shards)(root))


def make_data(a, stage, root, rnd=None):
    kind = SHARD_DIRS[stage]
    if have_data(stage, root, rnd):
        return
    cmd = a.data_cmd.get(kind)
    if not cmd:
        what = f"round {rnd} of the step shards" if rnd is not None else f"{root / kind}/ shards"
        sys.exit(f"train_models: {stage}: no {what} (docs/training.md; vln records them"
                 f"{' with the models exported by the previous stage' if stage != 'encoders' else ''}); "
                 f"give --data-cmd {kind}=CMD to make them here")
    cmd = cmd.replace("{round}", str(rnd if rnd is not None else 0))
    print(f"train_models: {stage}: making the data: {cmd}", flush=True)
    subprocess.run(cmd, shell=True, check=True, cwd=ROOT)
    if not have_data(stage, root, rnd):
        sys.exit(f"train_models: {cmd!r} ran but wrote no {kind} shards under {root}")


def export(a, stems):
    cmd = [sys.executable, str(HERE / "export_checkpoints.py"), "vln", "--ckpt", str(a.ckpt), "--out", str(a.out)]
    if stems is not None:
        cmd += ["--only", *stems]
    print("train_models: " + " ".join(shlex.quote(c) for c in cmd), flush=True)
    t0 = time.time()
    p = subprocess.run(cmd, cwd=ROOT)
    if p.returncode != 0:
        sys.exit(f"train_models: the export failed (exit {p.returncode})")
    return time.time() - t0


def vln_check(a):
    exe = ROOT / "target/release/vln"
    if not exe.is_file():
        print("train_models: no target/release/vln: `vln models check` skipped", flush=True)
        return None
    p = subprocess.run([str(exe), "models", "check", str(a.out)], cwd=ROOT, capture_output=True, text=True)
    print(p.stdout[-4000:] + p.stderr[-2000:], flush=True)
    if p.returncode != 0:
        sys.exit(f"train_models: `vln models check {a.out}` failed")
    return True


def write_text_tokenizers(out):
    """The R2R / RxR tokenizer.json files beside where their text encoders will be: vln tokenises
    the step shards' instructions (instr_ids) with them before the planner stage has exported
    its text encoders. They are build_models.py's synthetic tokenizers, which the planner stage
    trains on and its export writes again (the same files)."""
    import models_vocab as V
    out.mkdir(parents=True, exist_ok=True)
    for stem in ("text_encoder", "text_encoder_rxr"):
        V.write_json(M.tokenizer_json(M.STEMS[stem][3])[0], out / f"{stem}.tokenizer.json")


def run_stage(a, cfg, stage, rounds=None):
    t0 = time.time()
    if rounds is not None:
        cfg.rounds = rounds
        cfg.tag = f".round{max(rounds)}" if a.dagger else ""
    TR.STAGES[stage](cfg)
    secs = time.time() - t0
    exp = 0.0 if a.no_export else export(a, M.STAGE_STEMS[stage])
    if stage == "encoders" and not a.no_export:
        write_text_tokenizers(a.out)
    return secs, exp


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("stage", choices=["encoders", "waypoints", "planner", "export", "all"])
    ap.add_argument("--data", type=Path, default=ROOT / "target/train", help="data root (docs/training.md)")
    ap.add_argument("--ckpt", type=Path, default=None, help="checkpoints (default DATA/ckpt)")
    ap.add_argument("--logs", type=Path, default=None, help="logs (default DATA/logs)")
    ap.add_argument("--plots", type=Path, default=ROOT / "docs/training", help="loss-curve PNGs")
    ap.add_argument("--out", type=Path, default=ROOT / "models/trained", help="the exported model set")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (1: on a 2-core machine shared with other jobs two threads ran 2x slower)")
    ap.add_argument("--arch", choices=["default", "tiny"], default="default")
    ap.add_argument("--budget", action="append", default=[], metavar="NAME=STEPS")
    ap.add_argument("--eval-every", type=int, default=250)
    ap.add_argument("--rounds", type=int, nargs="+", help="planner: train on these DAgger rounds only")
    ap.add_argument("--dagger", type=int, default=0, help="planner/all: train after each of the rounds 0..N-1")
    ap.add_argument("--data-cmd", action="append", default=[], metavar="KIND=CMD",
                    help="views / waypoints / steps: a command that writes the missing shards")
    ap.add_argument("--no-export", action="store_true")
    ap.add_argument("--check", action="store_true", help="run `vln models check` on the export at the end")
    ap.add_argument("--smoke", action="store_true",
                    help="fake shards (vlntrain.fake_data), tiny widths, a few steps per module, all under "
                         "target/train-smoke: the whole chain in seconds")
    a = ap.parse_args(argv)
    a.data_cmd = dict(x.split("=", 1) for x in a.data_cmd)
    if a.smoke:
        base = ROOT / "target/train-smoke"
        a.data, a.ckpt, a.logs, a.plots, a.out = base / "data", base / "ckpt", base / "logs", base / "plots", base / "models"
        a.arch = "tiny"
        import shutil
        if a.stage in ("all", "encoders") and base.exists():
            shutil.rmtree(base)
        if not (a.data / "views").is_dir():
            from vlntrain import fake_data
            fake_data.write_all(a.data, a.seed)
    a.ckpt = a.ckpt or a.data / "ckpt"
    a.logs = a.logs or a.data / "logs"
    budgets = {}
    for x in a.budget:
        k, v = x.split("=", 1)
        if k not in TR.BUDGETS:
            sys.exit(f"train_models: --budget {k}: no such budget ({', '.join(TR.BUDGETS)})")
        budgets[k] = int(v)
    cfg = TR.Config(root=a.data, ckpt=a.ckpt, logs=a.logs, plots=a.plots, seed=a.seed, threads=a.threads,
                    arch=a.arch, smoke=a.smoke, budgets=budgets, eval_every=a.eval_every, rounds=a.rounds)
    t_all = time.time()
    report = {}
    opened = []
    if a.smoke:  # val_unseen must never be read: record every shard opened
        real = D.read_shard

        def spy(path, names=None):
            opened.append(str(path))
            return real(path, names)
        D.read_shard = spy
    try:
        if a.stage == "export":
            report["export"] = export(a, None)
        stages = ["encoders", "waypoints", "planner"] if a.stage == "all" else ([a.stage] if a.stage != "export" else [])
        for stage in stages:
            if stage == "planner" and a.dagger:
                for r in range(a.dagger):
                    make_data(a, stage, a.data, r)
                    report[f"planner.round{r}"] = run_stage(a, cfg, stage, list(range(r + 1)))
                continue
            make_data(a, stage, a.data)
            report[stage] = run_stage(a, cfg, stage)
    except D.DataError as e:
        sys.exit(f"train_models: {e}")
    if a.smoke:
        bad = [p for p in opened if "val_unseen" in p]
        if bad:
            sys.exit(f"train_models: --smoke: val_unseen shards were read: {bad}")
    if (a.check or a.smoke) and a.stage in ("all", "export") and not a.no_export:
        vln_check(a)
    total = time.time() - t_all
    for k, v in report.items():
        if isinstance(v, tuple):
            print(f"train_models: {k}: {v[0]:.1f} s training, {v[1]:.1f} s export", flush=True)
    print(f"train_models: {a.stage} done in {total:.1f} s" + (f" (smoke run under {a.data.parent})" if a.smoke else ""),
          flush=True)
    if a.smoke:
        (a.logs / "smoke.json").write_text(json.dumps({"total_s": total, **{k: v for k, v in report.items()}}, indent=2))


if __name__ == "__main__":
    main()
