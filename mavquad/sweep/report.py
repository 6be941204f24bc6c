"""A finished sweep as files: results.parquet and results.csv (a row a flight), summary.md, PNG figures.

Outcome labels: ``completed``; ``mission lost`` (completed, but the final distance to the
reference exceeds the threshold, ``LOST_M`` by default: the vehicle flew on but not where it was
told); ``ground impact``, ``loss of control`` (attitude beyond the limit), ``diverged`` (the
crash types of ``closed_loop.END_REASONS``). A failure is anything but ``completed``; the failure
rate carries its 95 % Wilson score interval.

Figures: for two varied keys, a map of outcome and one of RMS error over them (one per value of
a third varied key, side by side); for one, curves of the errors against it; for a Monte Carlo,
distributions of the errors and tilt and each sampled key against the RMS error. With the linear
prediction (``table(..., linear=)``, ``mavquad.sweep.overlay``) the table gains ``linear_stable``
and ``linear_radius`` and the maps draw the predicted boundary over the cells: a black edge
between cells of opposite verdict, hatching on the predicted-unstable ones.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from mavquad.sweep.keys import Key, Value
from mavquad.sweep.overlay import Prediction
from mavquad.sweep.spec import SweepSpec

__all__ = ["LOST_M", "OUTCOMES", "outcome_labels", "table", "wilson", "write_all"]

LOST_M = 1.0  # final distance to the reference above which a completed flight counts as a lost mission
OUTCOMES = ("completed", "mission lost", "ground impact", "loss of control", "diverged")
_CRASHES = OUTCOMES[2:]  # by closed_loop.END_REASONS code 1, 2, 3
_COLOURS = ("#2ca02c", "#ffbf00", "#8c564b", "#d62728", "#222222")
METRICS = ("end_time_s", "rms_error_m", "max_error_m", "final_error_m", "final_heading_error_deg", "max_tilt_deg",
           "saturated_s")


def outcome_labels(summary: np.ndarray, lost_m: float = LOST_M) -> list[str]:
    """Each flight's outcome label (module docstring)."""
    return [(OUTCOMES[1] if s["final_error_m"] > lost_m else OUTCOMES[0]) if s["outcome"] == 0
            else _CRASHES[int(s["outcome"]) - 1] for s in summary]


def wilson(failures: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score interval of a proportion (95 % by default)."""
    if n == 0:
        return (0.0, 1.0)
    p = failures / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (max(0.0, centre - half), min(1.0, centre + half))


def table(spec: SweepSpec, keys: Mapping[str, Key], rows: Sequence[tuple[dict[str, Value], int]],
          summary: np.ndarray, lost_m: float = LOST_M, linear: Sequence[Prediction] | None = None) -> pa.Table:
    """One row per flight: its index, each varied key under its own name, sample and seed, outcome, figures;
    with ``linear``, each flight's linear verdict and spectral radius."""
    cols: dict[str, pa.Array] = {"flight": pa.array(np.arange(len(rows)), pa.int64())}
    for name in spec.keys:
        kind = keys[name].kind
        cols[name] = pa.array([r[name] for r, _ in rows],
                              {float: pa.float64(), int: pa.int64(), bool: pa.bool_(), str: pa.string()}[kind])
    if spec.monte_carlo:
        cols["sample"] = pa.array([j for _, j in rows], pa.int64())
        cols["seed"] = pa.array(np.full(len(rows), spec.seed), pa.int64())
    cols["outcome"] = pa.array(outcome_labels(summary, lost_m), pa.string())
    for name in METRICS:
        cols[name] = pa.array(summary[name], pa.float64())
    if linear is not None:
        cols["linear_stable"] = pa.array([p.stable for p in linear], pa.bool_())
        cols["linear_radius"] = pa.array([p.radius for p in linear], pa.float64())
    return pa.table(cols)


def _stats(t: pa.Table) -> str:
    outcome = np.array(t["outcome"].to_pylist())
    n = len(outcome)
    lines = ["| outcome | flights | share |", "|---|---:|---:|"]
    lines += [f"| {o} | {np.sum(outcome == o)} | {np.mean(outcome == o):.1%} |" for o in OUTCOMES
              if np.any(outcome == o)]
    fails = int(np.sum(outcome != OUTCOMES[0]))
    lo, hi = wilson(fails, n)
    lines += ["", f"**Failure rate** (anything but completed): {fails}/{n} = {fails / max(n, 1):.2%}, "
              f"95 % Wilson interval [{lo:.2%}, {hi:.2%}]", ""]
    ok = outcome != "diverged"
    lines += ["| figure (flights not diverged) | min | 5 % | median | 95 % | max |", "|---|---:|---:|---:|---:|---:|"]
    for name in METRICS:
        v = t[name].to_numpy()[ok]
        if len(v):
            q = np.quantile(v, (0, 0.05, 0.5, 0.95, 1))
            lines.append(f"| {name} | " + " | ".join(f"{x:.4g}" for x in q) + " |")
    return "\n".join(lines) + "\n"


def _text_map(t: pa.Table, spec: SweepSpec) -> str:
    """Two varied keys, one flight per cell: the outcome map as a table of letters."""
    (vx, vy) = spec.varies[:2]
    letter = {o: o[0].upper() if o != "loss of control" else "A" for o in OUTCOMES}
    letter["mission lost"] = "L"
    out = {(r[vx.key], r[vy.key]): r["outcome"] for r in t.select([vx.key, vy.key, "outcome"]).to_pylist()}
    lines = [f"Outcome map (C completed, L mission lost, G ground impact, A loss of control (attitude), D diverged); "
             f"columns {vx.key}, rows {vy.key}:", "", "| " + vy.key + " \\ " + vx.key + " | "
             + " | ".join(f"{x:g}" if isinstance(x, float) else str(x) for x in vx.values) + " |",
             "|---|" + "---|" * len(vx.values)]
    for y in vy.values:
        lines.append(f"| {y:g} | " if isinstance(y, float) else f"| {y} | ")
        lines[-1] += " | ".join(letter[out[(x, y)]] for x in vx.values) + " |"
    return "\n".join(lines) + "\n"


def _summary_md(t: pa.Table, spec: SweepSpec, header: str, lost_m: float) -> str:
    parts = [f"# Sweep summary\n\n{header}\n", f"{t.num_rows} flights; mission lost: completed with a final error "
             f"above {lost_m:g} m.\n"]
    parts += [f"- vary `{v.key}`: {', '.join(map(str, v.values))}" for v in spec.varies]
    parts += [f"- sample `{s.key}`: {s.distribution}({s.a:g}, {s.b:g})" for s in spec.samples]
    if spec.monte_carlo:
        parts.append(f"- {spec.n_samples} samples, seed {spec.seed}")
    parts += ["", _stats(t)]
    if len(spec.varies) == 2 and not spec.monte_carlo:
        parts.append(_text_map(t, spec))
    return "\n".join(parts)


def _label(v: Value) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _draw_boundary(ax: object, stable: np.ndarray) -> None:
    """Black edges between cells of opposite predicted verdict; hatching on predicted-unstable cells."""
    from matplotlib.patches import Rectangle

    ny, nx = stable.shape
    for iy in range(ny):
        for ix in range(nx):
            if stable[iy, ix] == 0:
                ax.add_patch(Rectangle((ix - 0.5, iy - 0.5), 1, 1, fill=False, hatch="///", lw=0,  # type: ignore[attr-defined]
                                       edgecolor="0.15", alpha=0.45))
            if ix + 1 < nx and {stable[iy, ix], stable[iy, ix + 1]} == {0.0, 1.0}:
                ax.plot([ix + 0.5, ix + 0.5], [iy - 0.5, iy + 0.5], color="k", lw=2.5)  # type: ignore[attr-defined]
            if iy + 1 < ny and {stable[iy, ix], stable[iy + 1, ix]} == {0.0, 1.0}:
                ax.plot([ix - 0.5, ix + 0.5], [iy + 0.5, iy + 0.5], color="k", lw=2.5)  # type: ignore[attr-defined]


def _maps(plt: object, t: pa.Table, spec: SweepSpec, out: Path) -> list[Path]:
    """Outcome and RMS maps over the first two varied keys; one panel per value of a third."""
    from matplotlib.colors import BoundaryNorm, ListedColormap, LogNorm

    vx, vy = spec.varies[:2]
    facets: tuple[Value | None, ...] = spec.varies[2].values if len(spec.varies) > 2 else (None,)
    data = t.to_pylist()
    single = not spec.monte_carlo
    boundary = single and "linear_stable" in t.column_names
    paths = []
    for what in ("outcome", "rms"):
        fig, axes = plt.subplots(1, len(facets), figsize=(4.2 * len(facets) + 1.2, 4.2), squeeze=False)  # type: ignore[attr-defined]
        for ax, facet in zip(axes[0], facets, strict=True):
            grid = np.full((len(vy.values), len(vx.values)), np.nan)
            stable = np.full_like(grid, np.nan)  # 1 predicted stable, 0 unstable, NaN no verdict
            for iy, y in enumerate(vy.values):
                for ix, x in enumerate(vx.values):
                    cell = [r for r in data if r[vx.key] == x and r[vy.key] == y
                            and (facet is None or r[spec.varies[2].key] == facet)]
                    if boundary and cell[0]["linear_stable"] is not None:
                        stable[iy, ix] = float(cell[0]["linear_stable"])
                    if what == "rms":
                        rms = [r["rms_error_m"] for r in cell if r["rms_error_m"] == r["rms_error_m"]]
                        grid[iy, ix] = np.median(rms) if rms else np.nan
                    elif single:
                        grid[iy, ix] = OUTCOMES.index(cell[0]["outcome"])
                    else:
                        grid[iy, ix] = np.mean([r["outcome"] != OUTCOMES[0] for r in cell])
            if what == "rms":
                finite = grid[np.isfinite(grid) & (grid > 0)]
                norm = LogNorm(max(finite.min(), 1e-3), max(finite.max(), 2e-3)) if len(finite) else None
                im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis", norm=norm)
                fig.colorbar(im, ax=ax, label="RMS error (m)" + ("" if single else ", median"))
            elif single:
                im = ax.imshow(grid, origin="lower", aspect="auto", cmap=ListedColormap(_COLOURS),
                               norm=BoundaryNorm(np.arange(len(OUTCOMES) + 1) - 0.5, len(OUTCOMES)))
            else:
                im = ax.imshow(grid, origin="lower", aspect="auto", cmap="Reds", vmin=0, vmax=1)
                fig.colorbar(im, ax=ax, label="failure rate")
            if boundary:
                _draw_boundary(ax, stable)
            ax.set_xticks(range(len(vx.values)), [_label(v) for v in vx.values], rotation=60, fontsize=7)
            ax.set_yticks(range(len(vy.values)), [_label(v) for v in vy.values], fontsize=7)
            ax.set_xlabel(vx.key)
            ax.set_ylabel(vy.key)
            if facet is not None:
                ax.set_title(f"{spec.varies[2].key} = {_label(facet)}", fontsize=9)
        if what == "outcome" and single:
            from matplotlib.patches import Patch

            handles = [Patch(color=c, label=o) for c, o in zip(_COLOURS, OUTCOMES, strict=True)]
            if boundary:
                handles += [plt.Line2D([], [], color="k", lw=2.5, label="linear boundary"),  # type: ignore[attr-defined]
                            Patch(facecolor="white", edgecolor="0.15", hatch="///", label="predicted unstable")]
            fig.legend(handles=handles, loc="upper center", ncol=len(handles), fontsize=8, frameon=False)
        fig.tight_layout(rect=(0, 0, 1, 0.92))
        path = out / f"sweep_{what}_map.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)  # type: ignore[attr-defined]
        paths.append(path)
    return paths


def _curves(plt: object, t: pa.Table, spec: SweepSpec, out: Path) -> Path:
    """One varied key: the errors against it, markers coloured by outcome."""
    v = spec.varies[0]
    numeric = all(isinstance(x, int | float) and not isinstance(x, bool) for x in v.values)
    pos = {x: (float(x) if numeric else i) for i, x in enumerate(v.values)}  # type: ignore[arg-type]
    xs = np.array([pos[x] for x in t[v.key].to_pylist()])
    outcome = t["outcome"].to_pylist()
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))  # type: ignore[attr-defined]
    for ax, name in zip(axes, ("rms_error_m", "max_error_m", "final_error_m"), strict=True):
        y = t[name].to_numpy()
        order = np.argsort(xs, kind="stable")
        ax.plot(xs[order], y[order], color="0.6", lw=1)
        for o, c in zip(OUTCOMES, _COLOURS, strict=True):
            m = np.array([x == o for x in outcome])
            if m.any():
                ax.scatter(xs[m], y[m], color=c, s=18, label=o, zorder=3)
        ax.set_xlabel(v.key)
        ax.set_ylabel(name)
        ax.set_yscale("log")
        if not numeric:
            ax.set_xticks(range(len(v.values)), [str(x) for x in v.values])
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    path = out / "sweep_curves.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)  # type: ignore[attr-defined]
    return path


def _monte_carlo(plt: object, t: pa.Table, spec: SweepSpec, out: Path) -> Path:
    """Distributions of the figures and each sampled key against the RMS error; the failure rate in the title."""
    outcome = np.array(t["outcome"].to_pylist())
    fails = int(np.sum(outcome != OUTCOMES[0]))
    lo, hi = wilson(fails, len(outcome))
    names = ("rms_error_m", "final_error_m", "max_tilt_deg")
    n = len(names) + len(spec.samples)
    cols = min(n, 4)
    fig, grid = plt.subplots(-(-n // cols), cols, figsize=(3.6 * cols, 3.4 * -(-n // cols)),  # type: ignore[attr-defined]
                             squeeze=False)
    axes = grid.ravel()
    for ax in axes[n:]:
        ax.set_visible(False)
    rms = t["rms_error_m"].to_numpy()
    for ax, name in zip(axes, names, strict=False):
        v = t[name].to_numpy()
        ax.hist(v[np.isfinite(v)], bins=40, color="#1f77b4")
        ax.set_xlabel(name)
        ax.set_ylabel("flights")
    for ax, s in zip(axes[len(names):n], spec.samples, strict=True):
        x = t[s.key].to_numpy()
        for o, c in zip(OUTCOMES, _COLOURS, strict=True):
            m = outcome == o
            if m.any():
                ax.scatter(x[m], rms[m], color=c, s=6, label=o)
        ax.set_xlabel(s.key)
        ax.set_ylabel("rms_error_m")
    axes[n - 1].legend(fontsize=7)
    fig.suptitle(f"{len(outcome)} flights: failure rate {fails / len(outcome):.2%} "
                 f"(95 % Wilson [{lo:.2%}, {hi:.2%}])")
    fig.tight_layout()
    path = out / "sweep_monte_carlo.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)  # type: ignore[attr-defined]
    return path


def write_all(out: Path, t: pa.Table, spec: SweepSpec, header: str, lost_m: float = LOST_M,
              figures: bool = True) -> list[Path]:
    """results.parquet, results.csv, summary.md and the figures into ``out``; the paths written."""
    pq.write_table(t, out / "results.parquet")
    pacsv.write_csv(t, out / "results.csv")
    (out / "summary.md").write_text(_summary_md(t, spec, header, lost_m))
    paths = [out / "results.parquet", out / "results.csv", out / "summary.md"]
    if not figures or not t.num_rows:
        return paths
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if len(spec.varies) in (2, 3):
        paths += _maps(plt, t, spec, out)
    elif len(spec.varies) == 1:
        paths.append(_curves(plt, t, spec, out))
    if spec.monte_carlo:
        paths.append(_monte_carlo(plt, t, spec, out))
    return paths

