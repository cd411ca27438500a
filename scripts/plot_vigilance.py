"""SMART's Fig. 8 from a `vln ablate` run of configs/ablate_smart_vigilance.toml: event nodes per
scene (EM-ART's F2 categories, the agent's agent_stats.paper_metrics.nodes_per_scene) and SR per
split against the vigilance rho, one point per variant, as a PNG and a Markdown table.

    .venv-torch/bin/python scripts/plot_vigilance.py results/runs/smart_vigilance-<stamp> [--out fig8.png]

matplotlib comes with the opt-in torch venv (scripts/setup.sh --torch); the main venv has none.
"""
import argparse
import json
from pathlib import Path


def points(ablation):
    """[(rho, nodes_per_scene, {split: (SR %, episodes)})] in rho order."""
    out = []
    for v in ablation["variants"]:
        s = v["summary"]
        rho = s["agent_stats"]["rho"]
        nodes = s["agent_stats"]["paper_metrics"]["nodes_per_scene"]
        rows = {f'{r["dataset"]} {r["split"]}': (100.0 * r["summary"]["sr"], r["summary"]["episodes"])
                for r in s["rows"] if r.get("language") is None}
        out.append((rho, nodes, rows))
    return sorted(out, key=lambda p: p[0])


def table(pts):
    splits = sorted({k for _, _, rows in pts for k in rows})
    head = "| rho | event nodes per scene | " + " | ".join(f"SR {s}" for s in splits) + " |"
    lines = [head, "|" + "---|" * (2 + len(splits))]
    for rho, nodes, rows in pts:
        cells = [f"{rows[s][0]:.1f} ({rows[s][1]} eps)" if s in rows else "–" for s in splits]
        lines.append(f"| {rho:.2f} | {nodes:.1f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("ablation", type=Path, help="the ablation folder (or its ablation.json)")
    ap.add_argument("--out", type=Path, help="PNG path (default: <ablation>/fig8_vigilance.png)")
    a = ap.parse_args()
    f = a.ablation / "ablation.json" if a.ablation.is_dir() else a.ablation
    try:
        ablation = json.loads(f.read_text())
        pts = points(ablation)
    except (OSError, ValueError, KeyError) as e:
        raise SystemExit(f"{f}: not a SMART ablation ({e})")
    if not pts:
        raise SystemExit(f"{f}: no variants")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=120)
    rhos = [p[0] for p in pts]
    ax.plot(rhos, [p[1] for p in pts], "o-", color="tab:blue", label="event nodes per scene")
    ax.set_xlabel("vigilance rho")
    ax.set_ylabel("event nodes per scene", color="tab:blue")
    ax2 = ax.twinx()
    for s in sorted({k for _, _, rows in pts for k in rows}):
        ax2.plot(rhos, [p[2].get(s, (float("nan"),))[0] for p in pts], "s--", label=f"SR {s}")
    ax2.set_ylabel("SR (%)")
    ax2.set_ylim(0, 100)
    lines = ax.get_legend_handles_labels()[0] + ax2.get_legend_handles_labels()[0]
    ax.legend(lines, [l.get_label() for l in lines], fontsize=7, loc="upper left")
    ax.set_title(f"SMART Fig. 8 layout: {ablation.get('name', '')}", fontsize=9)
    fig.tight_layout()
    out = a.out or (f.parent / "fig8_vigilance.png")
    fig.savefig(out)
    print(table(pts))
    print(f"\nplot in {out}")


if __name__ == "__main__":
    main()
