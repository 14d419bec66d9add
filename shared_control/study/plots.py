"""Figures of a study (PNG, matplotlib's Agg canvas; no pyplot, no global backend change).

:func:`make_plots` writes, into ``out_dir``:

* ``success.png``: success rate per gain mode and operator (Wilson CI bars), a panel per sweep value;
* ``differences.png`` (when there are comparisons): a forest plot, per key metric, of the mean paired
  difference against the baseline with its CI, a row per (operator, sweep value) cell, pooled first; filled
  markers where Holm's adjusted p is below ``1 - confidence``;
* ``dist_<metric>.png`` per key metric analysed (:data:`shared_control.study.stats.KEY_METRICS`): the
  distribution per gain mode (box and points), a panel per (sweep value, operator), with a grey line
  joining the points of one seed across neighbouring gain modes (the paired design);
* ``uncertainty.png``: hidden force and task time against the estimate's own 1-sigma position
  uncertainty at the trial's end, ``est_sd_translation_final_m`` (top row), and against the true error
  of the estimate then, ``est_err_translation_final_m`` (bottom row), coloured by gain mode; a row
  whose metric the records lack is left out. The end values, not the means over the trial: the camera
  approaches the hole, so a mean over the trial falls with the trial's length and would plot task time
  against itself. Within one scenario the estimator's uncertainty at the end differs little between
  seeds (the same error models and camera path); it spreads under a sweep of the error scales or the
  camera distance, while the true error spreads with every seed's calibration draw;
* ``sweep_<metric>.png`` for success and each key metric, when the study has a sweep: the mean per gain mode
  against the sweep value with its bootstrap CI as a band (success: rate and Wilson band), a panel per
  operator (and pooled).

Titles and axis labels give the metric, its unit and the number of trials; each PNG also carries its
title as PNG text (key ``Title``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from shared_control.errors import InputError
from shared_control.study.stats import (
    KEY_METRICS,
    POOLED,
    SUCCESS,
    StudyStats,
    metric_value,
    prepare_records,
    sweep_key,
)
from shared_control.study.stats_tables import label

COLOURS = {"none": "#7f7f7f", "fixed": "#1f77b4", "precision": "#ff7f0e", "thesis": "#2ca02c"}
_EXTRA = ("#9467bd", "#8c564b", "#e377c2", "#17becf")
UNCERTAINTY = "est_sd_translation_final_m"
ERROR = "est_err_translation_final_m"


def colour(gains: str, order: tuple[str, ...]) -> str:
    """Colour of a gain mode (fixed for the known modes)."""
    return COLOURS.get(gains, _EXTRA[order.index(gains) % len(_EXTRA)] if gains in order else "k")


def _figure(rows: int, cols: int, w: float = 3.4, h: float = 3.0):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    # fixed margins in inches (a layout engine would draw every figure twice: half the time of a report)
    width, height = 0.9 + w * cols, 0.9 + h * rows
    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    fig.subplots_adjust(left=0.75 / width, right=1 - 0.15 / width, bottom=0.6 / height, top=1 - 0.6 / height,
                        wspace=0.28, hspace=0.5)
    return fig, axes


def _save(fig, path: Path, out: list[Path], title: str) -> None:
    import textwrap

    width, height = fig.get_size_inches()
    lines = textwrap.wrap(title, width=max(30, int(width * 11)))  # ~11 characters an inch at 11 pt
    fig.suptitle("\n".join(lines), fontsize=11)
    fig.subplots_adjust(top=1 - (0.35 + 0.2 * len(lines)) / height)
    fig.savefig(path, dpi=110, metadata={"Title": title, "Software": "shared-control"})
    out.append(path)


def _sweep_label(sweep: tuple, keys: tuple[str, ...]) -> str:
    return ", ".join(f"{k.rsplit('.', 1)[-1]}={v}" for k, v in sweep) if sweep else ""


def _success_plot(stats: StudyStats, sweeps: list[tuple], path: Path, out: list[Path]) -> None:
    ops = list(stats.operators) + ([POOLED] if len(stats.operators) > 1 else [])
    fig, axes = _figure(1, len(sweeps), w=1.2 + 0.9 * len(ops))
    width = 0.8 / len(stats.gains)
    n_total = 0
    for ax, sw in zip(axes[0], sweeps):
        for j, g in enumerate(stats.gains):
            xs, ys, lo, hi = [], [], [], []
            for i, op in enumerate(ops):
                try:
                    r = stats.condition(g, op, sw).success
                except InputError:  # a missing cell is a gap in the bars
                    continue
                if r.rate is None or r.lo is None or r.hi is None:
                    continue
                n_total += r.n if op != POOLED else 0
                xs.append(i + (j - (len(stats.gains) - 1) / 2) * width)
                ys.append(r.rate)
                lo.append(max(0.0, r.rate - r.lo))
                hi.append(max(0.0, r.hi - r.rate))
            ax.bar(xs, ys, width * 0.95, yerr=[lo, hi], capsize=3, color=colour(g, stats.gains), label=g)
        ax.set_xticks(range(len(ops)), ops, rotation=15)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("success rate")
        ax.set_title(_sweep_label(sw, stats.sweep_keys) or "all trials", fontsize=9)
    axes[0][0].legend(title="gains", fontsize=8)
    pct = f"{100 * stats.confidence:g} %"
    _save(fig, path, out, f"Success rate by gain mode (Wilson {pct} CI); n = {n_total} trials")


def _distribution_plot(metric: str, recs: list[dict], stats: StudyStats, sweeps: list[tuple], path: Path,
                       out: list[Path]) -> None:
    fig, axes = _figure(len(sweeps), len(stats.operators), w=1.4 + 0.8 * len(stats.gains))
    n_total = 0
    for r_i, sw in enumerate(sweeps):
        for c_i, op in enumerate(stats.operators):
            ax = axes[r_i][c_i]
            cell = [r for r in recs if r["operator"] == op and r["sweep"] == sw]
            seeds = sorted({r["seed"] for r in cell})
            jitter = {s: (k / max(1, len(seeds) - 1) - 0.5) * 0.3 for k, s in enumerate(seeds)}
            values: dict[str, dict[int, float]] = {}
            for g in stats.gains:
                values[g] = {r["seed"]: v for r in cell if r["gains"] == g
                             and (v := metric_value(r, metric)) is not None}
            for a, b in zip(stats.gains, stats.gains[1:]):  # paired lines: same seed in neighbouring modes
                ia, ib = stats.gains.index(a), stats.gains.index(b)
                for s in values[a].keys() & values[b].keys():
                    ax.plot([ia + jitter[s], ib + jitter[s]], [values[a][s], values[b][s]], color="0.6", lw=0.6,
                            alpha=0.6, zorder=1)
            ticks = []
            for i, g in enumerate(stats.gains):
                vals = [values[g][s] for s in sorted(values[g])]
                n_total += len(vals)
                ticks.append(f"{g}\nn={len(vals)}")
                if not vals:
                    continue
                ax.boxplot([vals], positions=[i], widths=0.5, showfliers=False, manage_ticks=False,
                           medianprops={"color": "k"}, boxprops={"color": colour(g, stats.gains)}, zorder=2)
                ax.scatter([i + jitter[s] for s in sorted(values[g])], vals, s=12, color=colour(g, stats.gains),
                           zorder=3)
            ax.set_xticks(range(len(stats.gains)), ticks, fontsize=8)
            ax.set_xlim(-0.6, len(stats.gains) - 0.4)
            title = op + (f", {_sweep_label(sw, stats.sweep_keys)}" if sw else "")
            ax.set_title(title, fontsize=9)
            if c_i == 0:
                ax.set_ylabel(label(metric))
    note = " (successful trials)" if metric == "task_time_s" else ""
    _save(fig, path, out, f"{metric}{note} by gain mode; n = {n_total} trials; lines join one seed")


def _uncertainty_plot(recs: list[dict], stats: StudyStats, path: Path, out: list[Path]) -> bool:
    have = {k for r in recs for k, v in r["metrics"].items() if v is not None}
    rows = [(m, lab) for m, lab in ((UNCERTAINTY, "estimate's 1-sigma position uncertainty at the end [mm]"),
                                    (ERROR, "true position error of the estimate at the end [mm]")) if m in have]
    ys = [m for m in ("hidden_smoothed_mean_N", "hidden_mean_N", "hidden_impulse_Ns") if m in have][:1]
    ys += ["task_time_s"] if "task_time_s" in have else []
    if not rows or not ys:
        return False
    fig, axes = _figure(len(rows), len(ys), w=4.2, h=3.4)
    for axrow, (x_metric, xlab) in zip(axes, rows):
        for ax, y_metric in zip(axrow, ys):
            n = 0
            for g in stats.gains:
                pts = [(x, y) for r in recs if r["gains"] == g
                       and (x := metric_value(r, x_metric)) is not None and (y := metric_value(r, y_metric)) is not None]
                n += len(pts)
                if pts:
                    ax.scatter([1e3 * p[0] for p in pts], [p[1] for p in pts], s=12, alpha=0.75,
                               color=colour(g, stats.gains), label=f"{g} ({len(pts)})")
            ax.set_xlabel(xlab, fontsize=8)
            ax.set_ylabel(label(y_metric))
            note = ", successful trials" if y_metric == "task_time_s" else ""
            ax.set_title(f"{y_metric} (n = {n}{note})", fontsize=9)
            ax.legend(title="gains (n)", fontsize=7)
    _save(fig, path, out, "Against the estimate at the trial's end: " + " and ".join(m for m, _ in rows))
    return True


def _sweep_plot(metric: str, stats: StudyStats, sweeps: list[tuple], path: Path, out: list[Path]) -> None:
    ops = list(stats.operators) + ([POOLED] if len(stats.operators) > 1 else [])
    single = len(stats.sweep_keys) == 1
    numeric = single and all(sweep_key(sw[0][1])[0] == 0 for sw in sweeps if sw)
    xs = [float(sw[0][1]) for sw in sweeps] if numeric else list(range(len(sweeps)))
    fig, axes = _figure(1, len(ops), w=3.8)
    n_total = 0
    for ax, op in zip(axes[0], ops):
        for g in stats.gains:
            pts = []
            for x, sw in zip(xs, sweeps):
                try:
                    c = stats.condition(g, op, sw)
                except InputError:  # a missing cell is a gap in the curve
                    continue
                if metric == SUCCESS:
                    rate = c.success
                    pts.append((x, rate.rate, rate.lo, rate.hi, rate.n))
                else:
                    summary = c.summary(metric)
                    pts.append((x, summary.mean, summary.mean_lo, summary.mean_hi, summary.n))
            pts = [p for p in pts if p[1] is not None]
            if not pts:
                continue
            n_total += sum(p[4] for p in pts) if op != POOLED else 0
            col = colour(g, stats.gains)
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", color=col, label=g)
            band = [p for p in pts if p[2] is not None]
            if band:
                ax.fill_between([p[0] for p in band], [p[2] for p in band], [p[3] for p in band], color=col, alpha=0.2,
                                lw=0)
        if numeric:
            ax.set_xlabel(label(stats.sweep_keys[0]) if single else "sweep")
            vals = [x for x in xs if x > 0]
            if len(vals) == len(xs) and max(vals) / min(vals) >= 10:
                ax.set_xscale("log")
        else:
            ax.set_xticks(xs, [_sweep_label(sw, stats.sweep_keys) for sw in sweeps], rotation=20, fontsize=7)
            ax.set_xlabel("sweep")
        ax.set_ylabel("success rate" if metric == SUCCESS else label(metric))
        ax.set_title(f"operator {op}", fontsize=9)
    axes[0][0].legend(title="gains", fontsize=8)
    what = "rate, Wilson" if metric == SUCCESS else "mean, bootstrap"
    note = " (successful trials)" if metric == "task_time_s" else ""
    _save(fig, path, out, f"{metric}{note} against the sweep ({what} {100 * stats.confidence:g} % band); "
                          f"n = {n_total} trials")


def _differences_plot(stats: StudyStats, path: Path, out: list[Path]) -> bool:
    """Forest plot: per key metric, the mean paired difference (gains - baseline) and its CI per cell."""
    metrics = [SUCCESS] + [m for m in KEY_METRICS if m in stats.metrics]
    cells = list(dict.fromkeys((c.sweep, c.operator) for c in stats.comparisons))
    others = list(dict.fromkeys(c.gains for c in stats.comparisons))
    if not cells:
        return False
    cells.sort(key=lambda k: ([c.sweep for c in stats.comparisons].index(k[0]), k[1] != POOLED))
    cols = min(4, len(metrics))
    rows = -(-len(metrics) // cols)
    fig, axes = _figure(rows, cols, w=3.0, h=max(2.4, 0.9 + 0.32 * len(cells) * max(1, len(others)) ** 0.5))
    names = [(f"{op}, {_sweep_label(sw, stats.sweep_keys)}" if sw else op) for sw, op in cells]
    step = 0.7 / max(1, len(others))
    n_pairs = dict.fromkeys(others, 0)
    for k, m in enumerate(metrics):
        ax = axes[k // cols][k % cols]
        ax.axvline(0.0, color="0.5", lw=0.8)
        for j, g in enumerate(others):
            for i, (sw, op) in enumerate(cells):
                try:
                    d = stats.comparison(g, op, sw).diff(m)
                except InputError:
                    continue
                if d.mean is None:
                    continue
                if k == 0 and op != POOLED:
                    n_pairs[g] += d.n
                y = i + (j - (len(others) - 1) / 2) * step
                sig = d.p_holm is not None and d.p_holm < 1 - stats.confidence
                col = colour(g, stats.gains)
                if d.mean_lo is not None:
                    ax.plot([d.mean_lo, d.mean_hi], [y, y], color=col, lw=1.5)
                ax.plot([d.mean], [y], "o", ms=5, color=col, mfc=col if sig else "white",
                        label=g if i == 0 else None)
        ax.set_yticks(range(len(cells)), names if k % cols == 0 else [""] * len(cells), fontsize=7)
        ax.set_ylim(len(cells) - 0.5, -0.5)
        ax.set_xlabel(f"d {'success rate' if m == SUCCESS else label(m)}", fontsize=8)
        ax.set_title(m + (" (both succeeded)" if m == "task_time_s" else ""), fontsize=8)
    for k in range(len(metrics), rows * cols):
        axes[k // cols][k % cols].set_visible(False)
    fig.subplots_adjust(left=min(0.45, (0.25 + 0.055 * max(len(n) for n in names)) / fig.get_figwidth()))
    axes[0][0].legend(title="gains", fontsize=7)
    alpha = f"{1 - stats.confidence:.2g}"
    _save(fig, path, out, f"Paired differences d = gains - {stats.baseline}: mean and {100 * stats.confidence:g} % "
                          f"CI (filled: Holm p < {alpha}); pairs: "
                          + ", ".join(f"{n} {g}-{stats.baseline}" for g, n in n_pairs.items()))
    return True


def make_plots(records: Iterable[Mapping[str, Any]], stats: StudyStats, out_dir: str | Path) -> list[Path]:
    """Write the study's figures (module docstring) into ``out_dir`` (created) and return their paths.

    ``records`` are the records ``stats`` was computed from (:func:`shared_control.study.stats.analyze`);
    trials with status ``"error"`` are left out, as there.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    recs = [r for r in prepare_records(records) if r["status"] != "error"]
    sweeps = sorted({r["sweep"] for r in recs}, key=lambda s: [(k, sweep_key(v)) for k, v in s])
    out: list[Path] = []
    if not recs:
        return out
    _success_plot(stats, sweeps, out_dir / "success.png", out)
    _differences_plot(stats, out_dir / "differences.png", out)
    keys = [m for m in KEY_METRICS if m in stats.metrics]
    for m in keys:
        _distribution_plot(m, recs, stats, sweeps, out_dir / f"dist_{m}.png", out)
    _uncertainty_plot(recs, stats, out_dir / "uncertainty.png", out)
    if stats.sweep_keys:
        for m in [SUCCESS] + keys:
            _sweep_plot(m, stats, sweeps, out_dir / f"sweep_{m}.png", out)
    return out
