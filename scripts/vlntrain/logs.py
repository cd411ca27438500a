"""Training logs: one JSON line per logged value set (target/train/logs/<stage>.jsonl), loss-curve
PNGs (docs/training/<stage>.png), and wall times per module and stage (times.json)."""
import json
import time
from pathlib import Path


class Log:
    def __init__(self, log_dir, stage, fresh=True):
        self.dir = Path(log_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.stage = stage
        self.path = self.dir / f"{stage}.jsonl"
        if fresh and self.path.exists():
            self.path.unlink()
        self.t0 = time.time()

    def __call__(self, module, step, split="train", **values):
        rec = {"stage": self.stage, "module": module, "split": split, "step": int(step),
               "time": round(time.time() - self.t0, 3)}
        rec.update({k: (float(v) if v is not None else None) for k, v in values.items()})
        with open(self.path, "a", encoding="utf-8") as f:
            f.write(json.dumps(rec) + "\n")
        return rec


class Times:
    """Wall seconds per stage and per module (a module's own forward/backward/optimiser time
    where its loss is its own; the phase's time where modules train jointly)."""

    def __init__(self, path):
        self.path = Path(path)
        self.data = json.loads(self.path.read_text()) if self.path.is_file() else {}

    def set_stage(self, stage, total, modules, phases=None, extra=None):
        """Adds (or replaces) one entry; the file is read again first, so several writers
        (the stages, train_models.py's data commands) keep each other's entries."""
        self.data = json.loads(self.path.read_text()) if self.path.is_file() else {}
        self.data[stage] = {"total_s": round(total, 2), "modules_s": {k: round(v, 2) for k, v in modules.items()},
                            **({"phases_s": {k: round(v, 2) for k, v in phases.items()}} if phases else {}),
                            **(extra or {})}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.write_text(json.dumps(self.data, indent=2))


class Timer:
    """Accumulating wall-clock timers by name: `with timer("clip_image"): ...`."""

    def __init__(self):
        self.total = {}
        self._name = None

    def __call__(self, name):
        self._name = name
        return self

    def __enter__(self):
        self._t = time.perf_counter()
        self._cur = self._name
        return self

    def __exit__(self, *exc):
        self.total[self._cur] = self.total.get(self._cur, 0.0) + time.perf_counter() - self._t
        return False


def read(path):
    out = []
    p = Path(path)
    if p.is_file():
        for line in p.read_text(encoding="utf-8").splitlines():
            if line.strip():
                out.append(json.loads(line))
    return out


def plot(jsonl, png, title=None, keys=None):
    """One panel per module: every numeric value logged for it, train (thin, smoothed) and val
    (markers), against the step."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    recs = read(jsonl)
    if not recs:
        return None
    skip = {"stage", "module", "split", "step", "time"}
    modules = list(dict.fromkeys(r["module"] for r in recs))
    cols = 2 if len(modules) > 1 else 1
    rows = (len(modules) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(6.5 * cols, 3.4 * rows), squeeze=False)
    for ax, mod in zip(axes.ravel(), modules):
        rs = [r for r in recs if r["module"] == mod]
        names = [k for k in dict.fromkeys(k for r in rs for k in r) if k not in skip and (keys is None or k in keys)]
        for name in names:
            for split, style in (("train", "-"), ("val", "o-")):
                pts = [(r["step"], r[name]) for r in rs if r["split"] == split and r.get(name) is not None]
                if not pts:
                    continue
                xs, ys = zip(*pts)
                if split == "train" and len(ys) > 20:
                    k = max(1, len(ys) // 50)
                    ys = [sum(ys[max(0, i - k):i + 1]) / len(ys[max(0, i - k):i + 1]) for i in range(len(ys))]
                ax.plot(xs, ys, style, lw=1.0 if split == "train" else 1.5, ms=3, label=f"{name} ({split})")
        ax.set_title(mod, fontsize=10)
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes.ravel()[len(modules):]:
        ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    Path(png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(str(png), dpi=90)
    plt.close(fig)
    return png
