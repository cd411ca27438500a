#!/usr/bin/env python3
"""Train vln's `trained` model tree on the synthetic training data (docs/training.md) and export it.

    PY=.venv-torch/bin/python        # bash scripts/setup.sh --torch; cargo build --release
    $PY scripts/train_models.py all            # data, training and export, every stage in order
    $PY scripts/train_models.py all --smoke    # the whole chain on tiny fake shards (no vln data commands)
    $PY scripts/train_models.py encoders       # views/ -> shared: clip_image, clip_text, dinov2,
                                               #   semantic_encoder, depth_encoder, landmark_scorer
    $PY scripts/train_models.py waypoints      # waypoints/ -> etpnav: waypoint_predictor
    $PY scripts/train_models.py fild_waypoints # round-0 steps/ (wp_*) -> fild: fild_waypoint_predictor(_rgbd)
    $PY scripts/train_models.py planner        # steps/ -> every planner set of models.PLANNER_SETS
    $PY scripts/train_models.py export         # every checkpoint -> models/trained/<folder>/

`all` runs, skipping what is already there and complete (a `<prefix>.done` marker beside each
dataset's shards; a dataset without its marker is removed and made again):

  1. vln synth --plan configs/synth_train.toml --out target/train/episodes   (if r2r-ce/train.mcap is missing)
  2. vln train-data views      (the training scenes with prefix `train`, the bundled r2r-ce/train scenes `bundled`)
  3. the encoders stage; export models/trained/shared
  4. vln train-data waypoints  (same scenes, --models models/trained/shared)
  5. the waypoints stage; export etpnav/waypoint_predictor (and, untrained, the ETPNav planner set
     if none is exported yet: vln tokenises RxR instructions with text_encoder_rxr's tokenizer only
     when text_encoder_rxr.onnx exists in the folder)
  6. vln train-data steps round 0 (oracle, --waypoint-features) of the four episode files with
     --models models/trained/etpnav
  7. the fild_waypoints and planner stages; export every folder
  8. DAgger rounds k = 1..N (--dagger N, default 1): the four files with --policy dagger --beta B
     and the current ETPNav set, then every planner set retrained on the rounds 0..k (warm start:
     each set from its own round k-1 checkpoint, the same budget for every set), exported.

The `vln` binary: --vln or $VLN (default ./target/release/vln). Data command and stage wall
times go to target/train/logs/times.json (`data.*`, stage names); a summary table is printed at
the end. Checkpoints: target/train/ckpt/<set>/<stem>.pt (chosen on held-out data: the last
views / waypoint shard, the val_seen round-0 step shards for FILD-Nav's waypoint predictors, the
val_seen step shards' teacher-forced accuracy for the planner sets; never val_unseen) and
target/train/ckpt/last/<set>/<stem>.pt; per-set val_seen accuracies in
target/train/logs/planner_val_seen.json.

--budget NAME=STEPS sets optimiser steps (names: clip, dinov2, semantic_encoder, depth_encoder,
landmark_scorer, landmark_panoramas, waypoints, planner). --lr NAME=RATE sets a peak learning
rate (names: cnn, the image and depth encoders; transformer, the landmark scorer and waypoint
predictors; planner, every planner set).
"""
import argparse
import json
import os
import shlex
import shutil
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
    from vlntrain.logs import Times
except ImportError as e:  # pragma: no cover
    sys.exit(f"train_models: {e.name} is missing: run `bash scripts/setup.sh --torch` and use .venv-torch/bin/python")

STAGE_ORDER = ["encoders", "waypoints", "fild_waypoints", "planner"]
# the step-shard recordings of every round: (episodes file, dataset); {train} is the training
# split's episodes folder (DATA/episodes, target/train/episodes by default)
STEP_FILES = [("{train}/r2r-ce/train.mcap", "r2r-ce-train"),
              ("{train}/rxr-ce/train.mcap", "rxr-ce-train"),
              ("episodes/r2r-ce/train.mcap", "r2r-ce-bundledtrain"),
              ("episodes/r2r-ce/val_seen.mcap", "r2r-ce-val_seen")]


def dataset_file(dataset):
    return next(f for f, d in STEP_FILES if d == dataset)


def rel(p):
    """A path as the commands show it: relative to the repository root when inside it."""
    p = Path(p)
    try:
        return str(p.resolve().relative_to(ROOT))
    except ValueError:
        return str(p)


def stage_targets(stage):
    """The SET/STEM files a stage trains (what it exports)."""
    return [f"{st}/{s}" for (st, s), g in M.STAGE_OF.items() if g == stage]


# -------------------------------------------------------------------------------------------
# Data commands
# -------------------------------------------------------------------------------------------
class Data:
    """Runs vln's data commands, each once: skipped when its `.done` marker is there."""

    def __init__(self, a, times, summary):
        self.a, self.times, self.summary = a, times, summary
        self.vln = a.vln
        self.episodes = a.data / "episodes"  # the training split (vln synth's --out)

    def check_vln(self):
        if not Path(self.vln).is_file():
            sys.exit(f"train_models: no vln binary at {self.vln} (cargo build --release, or give --vln / $VLN)")

    def run(self, name, args, out=None, prefix=None, skip_if=None):
        """`vln ARGS`; out/prefix: the dataset's folder and shard prefix (marker out/prefix.done;
        leftovers prefix-*.safetensors of an unfinished run are removed first)."""
        marker = Path(out) / f"{prefix}.done" if out else None
        if (marker and marker.is_file()) or (skip_if is not None and skip_if.exists()):
            why = marker if marker and marker.is_file() else skip_if
            print(f"train_models: data {name}: done already ({why})", flush=True)
            self.summary.append((f"data {name}", None, "skipped (done)"))
            return
        self.check_vln()
        if marker:
            Path(out).mkdir(parents=True, exist_ok=True)
            stale = sorted(Path(out).glob(f"{prefix}-*.safetensors"))
            for p in stale:
                p.unlink()
            if stale:
                print(f"train_models: data {name}: removed {len(stale)} shards of an unfinished run", flush=True)
        cmd = [str(self.vln), *(rel(x) if isinstance(x, Path) else str(x) for x in args)]
        line = " ".join(shlex.quote(c) for c in cmd)
        print(f"train_models: data {name}: {line}", flush=True)
        t0 = time.time()
        p = subprocess.run(cmd, cwd=ROOT)
        secs = time.time() - t0
        if p.returncode != 0:
            sys.exit(f"train_models: data {name}: `{line}` failed (exit {p.returncode})")
        if marker:
            if not sorted(Path(out).glob(f"{prefix}-*.safetensors")):
                sys.exit(f"train_models: data {name}: `{line}` wrote no {prefix}-*.safetensors under {out}")
            marker.write_text(json.dumps({"command": line, "wall_s": round(secs, 1), "finished": time.strftime("%Y-%m-%d %H:%M:%S")}) + "\n")
        self.times.set_stage(f"data.{name}", secs, {}, extra={"command": line})
        self.summary.append((f"data {name}", secs, ""))

    def synth(self):
        ep = self.episodes
        self.run("synth", ["synth", "--plan", "configs/synth_train.toml", "--out", ep], skip_if=ep / "r2r-ce/train.mcap")

    def views(self):
        out = self.a.data / "views"
        self.run("views.train", ["train-data", "views", "--plan", "configs/synth_train.toml", "--scenes",
                                 self.episodes / "scenes", "--per-scene", 16, "--prefix", "train", "--out", out], out, "train")
        self.run("views.bundled", ["train-data", "views", "--plan", "configs/synth.toml", "--scenes", "episodes/scenes",
                                   "--splits", "r2r-ce/train", "--per-scene", 16, "--prefix", "bundled", "--out", out], out, "bundled")

    def waypoints(self):
        out, models = self.a.data / "waypoints", self.a.out / "shared"
        self.run("waypoints.train", ["train-data", "waypoints", "--plan", "configs/synth_train.toml", "--scenes",
                                     self.episodes / "scenes", "--models", models, "--per-scene", 100, "--prefix",
                                     "train", "--out", out], out, "train")
        self.run("waypoints.bundled", ["train-data", "waypoints", "--plan", "configs/synth.toml", "--scenes",
                                       "episodes/scenes", "--splits", "r2r-ce/train", "--models", models, "--per-scene", 100,
                                       "--prefix", "bundled", "--out", out], out, "bundled")

    def steps(self, rnd):
        out, models = self.a.data / "steps", self.a.out / "etpnav"
        for episodes, dataset in STEP_FILES:
            prefix = f"{dataset}-{rnd}"
            episodes = Path(episodes.format(train=self.episodes)) if "{train}" in episodes else episodes
            args = ["train-data", "steps", "--episodes", episodes, "--models", models]
            sample = getattr(self.a, "step_sample", None)  # Data is also built from bare Namespaces (tests)
            if sample and "{train}" in dataset_file(dataset):
                args += ["--sample", sample]
            args += ["--policy", "oracle", "--waypoint-features"] if rnd == 0 else ["--policy", "dagger", "--beta", self.a.beta]
            self.run(f"steps.{prefix}", args + ["--prefix", prefix, "--out", out], out, prefix)


# -------------------------------------------------------------------------------------------
# Export, checks
# -------------------------------------------------------------------------------------------
def export(a, targets, ckpt=None):
    # paths relative to the repository (the exporter runs there): they end up in the files' metadata
    cmd = [sys.executable, str(HERE / "export_checkpoints.py"), "vln", "--ckpt", rel(ckpt or a.ckpt), "--out", rel(a.out)]
    if targets is not None:
        cmd += ["--only", *targets]
    print("train_models: " + " ".join(shlex.quote(c) for c in cmd), flush=True)
    t0 = time.time()
    p = subprocess.run(cmd, cwd=ROOT)
    if p.returncode != 0:
        sys.exit(f"train_models: the export failed (exit {p.returncode})")
    return time.time() - t0


def export_placeholders(a, cfg):
    """Seeded, untrained checkpoints of the ETPNav planner set (exported into etpnav/ only when
    it has none yet): `vln train-data steps` tokenises RxR-CE instructions with
    text_encoder_rxr.tokenizer.json only when text_encoder_rxr.onnx is in the model folder, so
    the folder needs one before round 0 is recorded (the oracle policy runs no planner). The
    planner stage replaces them."""
    if (a.out / "etpnav" / "text_encoder_rxr.onnx").is_file():
        return 0.0
    TR.seed_all(cfg.seed, cfg.threads)
    tmp = a.ckpt / "placeholder"
    for s in M.PLANNER_SETS["etpnav"]:
        arch = M.arch_for(s, cfg.arch)
        M.save_ckpt(TR.ckpt_path(tmp, "etpnav", s), s, arch, M.build(s, arch),
                    {"placeholder": "untrained (seeded init), exported before the planner stage so that vln train-data "
                                    "steps finds text_encoder_rxr; replaced by the planner stage"})
    print("train_models: etpnav/ has no planner set yet: exporting untrained placeholders (see export_placeholders)", flush=True)
    return export(a, [f"etpnav/{s}" for s in M.PLANNER_SETS["etpnav"]], ckpt=tmp)


def check_config(path, folder):
    """A minimal eval config for `vln models check --config` on one folder of the tree."""
    agent, opts = M.FOLDER_AGENTS[folder]
    lines = [f'name = "check_{folder.replace("-", "_")}"', "[episodes]", 'files = ["episodes/r2r-ce/val_seen.mcap"]',
             "[agent]", f'name = "{agent}"', 'waypoints = "model"', 'planner = "model"']
    tables = []
    for k, v in opts.items():
        if isinstance(v, dict):
            tables.append(f"[agent.{k}]\n" + "\n".join(f"{kk} = {json.dumps(vv)}" for kk, vv in v.items()))
        else:
            lines.append(f"{k} = {json.dumps(v)}")
    path.write_text("\n".join(lines + tables) + "\n")
    return path


def vln_check(a):
    """`vln models check` on every variant folder with its agent and options: the agent must load
    exactly the folder's files, and every file must pass its check."""
    exe = Path(a.vln)
    if not exe.is_file():
        print(f"train_models: no {exe}: `vln models check` skipped", flush=True)
        return None
    tmp = a.logs / "check-configs"
    tmp.mkdir(parents=True, exist_ok=True)
    bad = []
    for folder in M.FOLDER_AGENTS:
        d = a.out / folder
        cfg = check_config(tmp / f"{folder}.toml", folder)
        p = subprocess.run([str(exe), "models", "check", str(d), "--config", str(cfg)], cwd=ROOT, capture_output=True, text=True)
        line = next((ln for ln in p.stdout.splitlines() if " loads " in ln and "models from" in ln), "")
        loaded = sorted(x.strip() for x in line.split(": ", 1)[1].split(",")) if ": " in line else []
        extra = sorted(f"{s}.onnx" for s in M.FOLDER_EXTRA.get(folder, []))
        have = sorted(f.name for f in d.glob("*.onnx") if f.name not in extra)
        ok = p.returncode == 0 and loaded == have
        print(f"train_models: vln models check {d} ({M.FOLDER_AGENTS[folder][0]} {M.FOLDER_AGENTS[folder][1]}): "
              f"{'ok' if ok else 'FAILED'}, loads {len(loaded)} of the folder's {len(have) + len(extra)} files"
              + (f" (the others: {', '.join(extra)}, for vln train-data)" if extra else ""), flush=True)
        if not ok:
            print(p.stdout[-3000:] + p.stderr[-2000:], flush=True)
            if loaded != have:
                print(f"  loaded but not in the folder: {sorted(set(loaded) - set(have))}; "
                      f"in the folder but not loaded: {sorted(set(have) - set(loaded))}", flush=True)
            bad.append(folder)
    if bad:
        sys.exit(f"train_models: `vln models check` failed for {bad}")
    return True


# -------------------------------------------------------------------------------------------
def name_values(flag, given, known, what, parse):
    """NAME=VALUE options (--budget, --lr): a bad name or value exits with a usage line."""
    out = {}
    for x in given:
        k, _, v = x.partition("=")
        if k not in known:
            sys.exit(f"train_models: {flag} {k}: no such {what} ({', '.join(known)})")
        try:
            out[k] = parse(v)
        except ValueError:
            sys.exit(f"train_models: {flag} {x}: expected {k}=<{parse.__name__}>")
    return out


def arch_overrides(given):
    """--arch-set STEM.KEY=INT: {stem: {key: int}}; the key must be an integer size of the stem's arch."""
    out = {}
    for x in given:
        name, _, v = x.partition("=")
        stem, _, key = name.partition(".")
        if stem not in M.STEMS:
            sys.exit(f"train_models: --arch-set {x}: no module {stem!r} ({', '.join(M.STEMS)})")
        sizes = [k for k, val in M.arch_for(stem).items() if type(val) is int and k != "vocab"]  # not bools
        if key not in sizes:
            sys.exit(f"train_models: --arch-set {x}: {stem} has no size {key!r} ({', '.join(sizes)})")
        try:
            out.setdefault(stem, {})[key] = int(v)
        except ValueError:
            sys.exit(f"train_models: --arch-set {x}: expected {name}=<int>")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("stage", choices=STAGE_ORDER + ["export", "all"])
    ap.add_argument("--data", type=Path, default=ROOT / "target/train", help="data root (docs/training.md)")
    ap.add_argument("--ckpt", type=Path, default=None, help="checkpoints (default DATA/ckpt)")
    ap.add_argument("--logs", type=Path, default=None, help="logs (default DATA/logs)")
    ap.add_argument("--plots", type=Path, default=ROOT / "docs/training", help="loss-curve PNGs")
    ap.add_argument("--out", type=Path, default=ROOT / "models/trained", help="the exported model tree")
    ap.add_argument("--vln", default=os.environ.get("VLN", str(ROOT / "target/release/vln")),
                    help="the vln binary for the data commands (default $VLN or ./target/release/vln)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (1: on a 2-core machine shared with other jobs two threads ran 2x slower)")
    ap.add_argument("--arch", choices=["default", "tiny"], default="default")
    ap.add_argument("--budget", action="append", default=[], metavar="NAME=STEPS")
    ap.add_argument("--lr", action="append", default=[], metavar="NAME=RATE")
    ap.add_argument("--eval-every", type=int, default=250)
    ap.add_argument("--rounds", type=int, nargs="+", help="planner: train on these DAgger rounds only (default all)")
    ap.add_argument("--warm-start", action="store_true", help="planner: start every set from its chosen checkpoint (on a fresh machine: scripts/recover_checkpoints.py rebuilds them from models/trained)")
    ap.add_argument("--arch-set", action="append", default=[], metavar="STEM.KEY=INT",
                    help="change one size of a module's architecture (e.g. planner.width=128, planner.layers=3); "
                         "it is saved in the checkpoint and exported as vln.arch")
    ap.add_argument("--fresh", nargs="+", default=[], metavar="STEM",
                    help="planner with --warm-start: build these modules from the seed (a changed --arch-set) "
                         "and warm-start the rest of each set")
    ap.add_argument("--sets", nargs="+", choices=list(M.PLANNER_SETS), help="planner: only these sets")
    ap.add_argument("--tag", default="", help="one stage: appended to its log, plot, times and checkpoint-stage "
                                               "names, as `all` names its DAgger rounds (.round0, .round1)")
    ap.add_argument("--step-sample", type=int, default=None, metavar="N",
                    help="all: record the planner steps of N episodes of each synthetic training file, spread "
                         "evenly over its scenes (default: every episode)")
    ap.add_argument("--from", dest="start", choices=["encoders", "waypoints", "steps"], default="encoders",
                    help="all: begin at this stage, using the checkpoints and exports of the earlier ones "
                         "from a previous run")
    ap.add_argument("--dagger", type=int, default=1, help="all: DAgger rounds after round 0 (default 1)")
    ap.add_argument("--beta", type=float, default=0.5, help="all: DAgger's probability of executing the oracle's choice")
    ap.add_argument("--no-export", action="store_true")
    ap.add_argument("--check", action="store_true", help="run `vln models check` on every exported folder at the end")
    ap.add_argument("--smoke", action="store_true",
                    help="fake shards (vlntrain.fake_data, with a DAgger round 1), tiny widths, a few steps per module, "
                         "no vln data commands, all under target/train-smoke: the whole chain in about a minute")
    a = ap.parse_args(argv)
    if a.smoke:
        base = ROOT / "target/train-smoke"
        a.data, a.ckpt, a.logs, a.plots, a.out = base / "data", base / "ckpt", base / "logs", base / "plots", base / "models"
        a.arch = "tiny"
        if a.stage in ("all", "encoders") and base.exists():
            shutil.rmtree(base)
        if not (a.data / "views").is_dir():
            from vlntrain import fake_data
            fake_data.write_all(a.data, a.seed)
    a.ckpt = a.ckpt or a.data / "ckpt"
    a.logs = a.logs or a.data / "logs"
    budgets = name_values("--budget", a.budget, TR.BUDGETS, "budget", int)
    rates = name_values("--lr", a.lr, TR.LR, "rate", float)
    overrides = arch_overrides(a.arch_set)
    unknown = [s for s in a.fresh if s not in M.STEMS]
    if unknown:
        sys.exit(f"train_models: --fresh {' '.join(unknown)}: no such module ({', '.join(M.STEMS)})")
    cfg = TR.Config(root=a.data, ckpt=a.ckpt, logs=a.logs, plots=a.plots, seed=a.seed, threads=a.threads,
                    arch=a.arch, smoke=a.smoke, budgets=budgets, rates=rates, eval_every=a.eval_every, rounds=a.rounds,
                    warm_start=a.warm_start, planner_sets=a.sets, arch_overrides=overrides, fresh=a.fresh)
    times = Times(a.logs / "times.json")
    summary = []  # (what, seconds or None, note)
    data = Data(a, times, summary)
    t_all = time.time()
    opened = []
    if a.smoke:  # val_unseen must never be read: record every shard opened
        real = D.read_shard

        def spy(path, names=None):
            opened.append(str(path))
            return real(path, names)
        D.read_shard = spy

    def train(stage, targets=None, tag="", rounds=None, warm=None):
        cfg.tag = tag
        if rounds is not None:
            cfg.rounds = rounds
        if warm is not None:
            cfg.warm_start = warm
        t0 = time.time()
        TR.STAGES[stage](cfg)
        summary.append((f"train {stage}{tag}", time.time() - t0, ""))
        if not a.no_export:
            secs = export(a, targets if targets is not None else stage_targets(stage))
            summary.append((f"export {stage}{tag}", secs, ""))

    try:
        if a.stage == "export":
            summary.append(("export", export(a, None), ""))
        elif a.stage != "all":
            train(a.stage, tag=a.tag)
        else:
            live = not a.smoke  # the smoke run has its fake shards and runs no vln command
            if live:
                data.synth()
                data.views()
            if a.start == "encoders":
                train("encoders")
            if a.start in ("encoders", "waypoints"):
                if live:
                    data.waypoints()
                train("waypoints")
            if live:
                if not a.no_export:
                    summary.append(("export placeholders", export_placeholders(a, cfg), "untrained ETPNav planner set"))
                data.steps(0)
            train("fild_waypoints")
            rounds_present = sorted({r for d, rs in D.step_shards(a.data).items() if "train" in d for r in rs})
            train("planner", targets=[f"{st}/{s}" for st, v in M.PLANNER_SETS.items() for s in v],
                  tag=".round0" if a.dagger else "", rounds=[0], warm=False)
            for k in range(1, a.dagger + 1):
                if live:
                    data.steps(k)
                elif k not in rounds_present:
                    print(f"train_models: --smoke: the fake shards have no round {k}: DAgger stops", flush=True)
                    break
                train("planner", targets=[f"{st}/{s}" for st, v in M.PLANNER_SETS.items() for s in v],
                      tag=f".round{k}", rounds=list(range(k + 1)), warm=True)
    except D.DataError as e:
        sys.exit(f"train_models: {e}")
    if a.smoke:
        bad = [p for p in opened if "val_unseen" in p]
        if bad:
            sys.exit(f"train_models: --smoke: val_unseen shards were read: {bad}")
    if (a.check or a.smoke) and a.stage in ("all", "export") and not a.no_export:
        t0 = time.time()
        vln_check(a)
        summary.append(("vln models check", time.time() - t0, ""))
    total = time.time() - t_all
    times.set_stage(f"train_models.{a.stage}", total, {k: v for k, v, _ in summary if v is not None},
                    extra={"summary": [[k, None if v is None else round(v, 1), n] for k, v, n in summary]})
    print("\ntrain_models: summary (wall time)\n  stage" + " " * 37 + "seconds  note", flush=True)
    for k, v, n in summary:
        print(f"  {k:42s} {'-' if v is None else f'{v:7.1f}':>7s}  {n}")
    print(f"  {'total':42s} {total:7.1f}", flush=True)
    print(f"train_models: {a.stage} done in {total:.1f} s" + (f" (smoke run under {a.data.parent})" if a.smoke else ""),
          flush=True)
    if a.smoke:
        (a.logs / "smoke.json").write_text(json.dumps({"total_s": total, "summary": summary}, indent=2))


if __name__ == "__main__":
    main()
