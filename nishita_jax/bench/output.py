"""Writing bench.md, bench.json and the log-log plot of time against error."""

from __future__ import annotations

import contextlib
import json
import math
import os
import platform
import subprocess

from ..stats import plain
from .core import Bench, markdown
from .measure import load_average

__all__ = ["write_outputs"]


def _plot(bench: Bench) -> str | None:
    try:  # optional, and slow to import
        import matplotlib
        import matplotlib.ticker

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        bench.say("matplotlib is not installed: no plot (pip install matplotlib)")
        return None
    problems = [p for p in dict.fromkeys(r.problem for r in bench.rows) if not p.endswith("-one")]
    if not problems:
        return None
    cols = min(3, len(problems))
    rows_n = math.ceil(len(problems) / cols)
    fig, axes = plt.subplots(rows_n, cols, figsize=(5.2 * cols, 4.2 * rows_n), squeeze=False)
    style = {"nishita-jax": ("C0", "o-"), "nishita-jax f32": ("C0", "x--"), "Radiance": ("C1", "s-"), "Mitsuba": ("C2", "^-")}
    for ax, problem in zip(axes.ravel(), problems):
        for system, (colour, fmt) in style.items():
            pts = [(r.rms, r.cold) for r in bench.rows if r.problem == problem and r.system == system and r.rms and r.cold
                   and r.extra.get("method", "auto") == "auto" and not r.extra.get("settings", {}).get("aa")]
            if pts:
                pts.sort(key=lambda p: p[1])
                ax.plot([p[1] for p in pts], [p[0] for p in pts], fmt, color=colour, label=system, ms=4)
        cache = [(r.rms, r.cold) for r in bench.rows if r.problem == problem and r.system == "Radiance" and r.extra.get("settings", {}).get("aa")]
        if cache:
            ax.plot([c[1] for c in cache], [c[0] for c in cache], "s", mfc="none", color="C1", label="Radiance -aa 0.2")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("cold wall seconds")
        ax.set_ylabel("RMS relative error")
        ax.set_title(problem)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes.ravel()[len(problems):]:
        ax.axis("off")
    fig.tight_layout()
    path = os.path.join(bench.out, "bench.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _peer_table(bench: Bench) -> list[dict]:
    return [{"problem": r.problem, "system": r.system, "settings": r.settings, "points": r.points, "cold s": r.cold, "warm s": r.warm,
             "RMS rel": r.rms, "max rel": r.max, "peak MiB": r.peak_mib} for r in bench.rows if not r.problem.endswith("-one")]


def _versions() -> dict:
    out = {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count()}
    # the commit measured: NISHITA_JAX_COMMIT for a copied tree, else the checkout this package lies in
    commit = os.environ.get("NISHITA_JAX_COMMIT")
    if not commit:
        with contextlib.suppress(OSError, subprocess.SubprocessError):
            proc = subprocess.run(["git", "-C", os.path.dirname(os.path.abspath(__file__)), "rev-parse", "--short", "HEAD"],
                                  capture_output=True, text=True, timeout=10)
            commit = proc.stdout.strip() if proc.returncode == 0 else None
    out["commit"] = commit
    for mod in ("numpy", "jax", "mitsuba", "pyradiance"):
        with contextlib.suppress(Exception):
            out[mod] = __import__(mod).__version__
    return out


def write_outputs(bench: Bench, started: str, load_before: list[float], final: bool = True) -> None:
    """bench.md, bench.json and bench.png into bench.out (final=False: the figures so far, quietly)."""
    os.makedirs(bench.out, exist_ok=True)
    tables = list(bench.tables)
    if bench.rows:
        tables.insert(0, ("Time against error: every system and setting (errors of the sensor totals against the reference)",
                          _peer_table(bench), None))
    plot = _plot(bench)
    lines = [f"# nishita-jax bench{' (quick)' if bench.quick else ''}", "",
             f"Started {started}; load average before {load_before}, after {load_average()}; {os.cpu_count()} CPUs; {_versions()}.", ""]
    for name, ref in bench.references.items():
        lines.append(f"* **{name}** ({ref.get('scene')}, {ref.get('points')} points): reference = {ref.get('reference')}; "
                     + "; ".join(f"{k} {v:.3%}" for k, v in ref.get("spread", {}).items()))
        if ref.get("flux_balance"):
            lines.append(markdown(f"{name}: flux balance of nishita-jax (exact: 0)", ref["flux_balance"]))
        if ref.get("shipped_scene_mismatch"):
            lines.append("  * shipped scene (not peer-compatible): " + "; ".join(f"{k} {v:+.2%}" for k, v in ref["shipped_scene_mismatch"].items()))
    for title, rows, keys in tables:
        lines.append(markdown(title, rows, keys))
    if bench.targets:
        lines.append(markdown("Targets of the issue", bench.targets, ["workload", "target", "met", "numbers"]))
    if bench.notes:
        lines += ["", "## Notes", ""] + [f"* {n}" for n in bench.notes]
    if plot:
        lines += ["", f"![time against error]({os.path.basename(plot)})"]
    with open(os.path.join(bench.out, "bench.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    data = {"started": started, "load_before": load_before, "load_after": load_average(), "quick": bench.quick, "versions": _versions(),
            "points": [r.public() for r in bench.rows], "references": bench.references, "workloads": bench.workloads,
            "targets": bench.targets, "notes": bench.notes, "tables": [{"title": t, "rows": r} for t, r, _ in tables]}
    with open(os.path.join(bench.out, "bench.json"), "w") as fh:
        # JSON has no NaN or infinity: null in their place
        json.dump(plain(data, nonfinite="null"), fh, indent=1)
    if final:
        if bench.rows:
            print(markdown(tables[0][0], tables[0][1]))
        print(f"\nwrote {os.path.join(bench.out, 'bench.md')}, bench.json" + (", bench.png" if plot else " (no plot)"))
