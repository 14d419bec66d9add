"""Presentation of :class:`shared_control.study.stats.StudyStats`: terminal table, Markdown and JSON.

The terminal table shows the key metrics (:data:`shared_control.study.stats.KEY_METRICS`); Markdown and
JSON hold every analysed metric. Units are read from the metric name's suffix (:func:`unit`).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

from shared_control.study.stats import family

if TYPE_CHECKING:
    from shared_control.study.stats import Comparison, Condition, StudyStats

#: Suffix of a metric name -> unit, longest suffix first.
UNITS = (("_N_per_m", "N/m"), ("_Ns", "N s"), ("_rad", "rad"), ("_N", "N"), ("_s", "s"), ("_m", "m"), ("_J", "J"))
#: Short column heads of the key metrics.
SHORT = {"success": "success", "task_time_s": "task time [s]", "hidden_smoothed_mean_N": "hidden smooth [N]",
         "hidden_mean_N": "hidden mean [N]", "hidden_impulse_Ns": "hidden imp. [N s]", "f_env_peak_N": "F_env peak [N]",
         "f_env_rms_N": "F_env rms [N]", "hand_rms_N": "hand rms [N]"}


def unit(metric: str) -> str:
    """The unit of a metric from its name (``""`` for counts, ratios and fractions)."""
    for suffix, u in UNITS:
        if metric.endswith(suffix):
            return u
    return ""


def label(metric: str) -> str:
    """``"name [unit]"`` (no brackets for a dimensionless metric)."""
    u = unit(metric)
    return f"{metric} [{u}]" if u else metric


def _g(v: float | None, digits: int = 4) -> str:
    return "-" if v is None else f"{v:.{digits}g}"


def _ci(lo: float | None, hi: float | None) -> str:
    return "-" if lo is None else f"[{_g(lo)}, {_g(hi)}]"


def _with_ci(v: float | None, lo: float | None, hi: float | None) -> str:
    return _g(v) if lo is None else f"{_g(v)} {_ci(lo, hi)}"


def _sweep_text(sweep: tuple, keys: tuple[str, ...]) -> str:
    if len(keys) == 1:
        return ", ".join(str(v) for _, v in sweep)
    return ", ".join(f"{k.rsplit('.', 1)[-1]}={v}" for k, v in sweep)


def _sweep_head(keys: tuple[str, ...]) -> str:
    return keys[0].rsplit(".", 1)[-1] if len(keys) == 1 else "sweep"


def _plain(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def stats_dict(st: StudyStats) -> dict[str, Any]:
    """JSON-ready dict of every figure; sweeps as ``{key: value}``."""
    d = dataclasses.asdict(st)
    for group in ("conditions", "comparisons"):
        for c in d[group]:
            c["sweep"] = dict(c["sweep"])
    d["rules"] = {"success_ci": "Wilson score", "mean_ci": "bootstrap expanded percentile (Hesterberg 2015)",
                  "paired_test": "Wilcoxon signed-rank on non-zero differences (exact, ties included); success: "
                                 "exact McNemar",
                  "effect_sizes": "rank_biserial (matched pairs, Kerby 2014), cohen_dz = mean(d)/sd(d)",
                  "multiplicity": "Holm across the metrics of each comparison, in two families: "
                                  "key (success and the key metrics) and other", "difference": "gains - baseline"}
    return _plain(d)


def _table(head: list[str], rows: list[list[str]], right_from: int) -> list[str]:
    w = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(head)]

    def line(cells: list[str]) -> str:
        return "  ".join(c.rjust(w[i]) if i >= right_from else c.ljust(w[i]) for i, c in enumerate(cells)).rstrip()

    return [line(head), line(["-" * x for x in w])] + [line(r) for r in rows]


def _cell_prefix(st: StudyStats, op: str, sweep: tuple) -> list[str]:
    return [op] + ([_sweep_text(sweep, st.sweep_keys)] if st.sweep_keys else [])


def _prefix_head(st: StudyStats) -> list[str]:
    return ["operator"] + ([_sweep_head(st.sweep_keys)] if st.sweep_keys else [])


def _header(st: StudyStats) -> list[str]:
    sweep = f"; sweep {', '.join(st.sweep_keys)}" if st.sweep_keys else ""
    pct = f"{100 * st.confidence:g} %"
    lines = [f"{st.n_records} trials; gain modes {', '.join(st.gains)}; operators {', '.join(st.operators)}{sweep}; "
             f"baseline {st.baseline}",
             f"CIs {pct}: success rate Wilson score; means and paired differences bootstrap expanded percentile "
             f"({st.n_boot} resamples, seed {st.seed})"]
    return lines + [f"note: {n}" for n in st.notes]


def _success_cell(c: Condition) -> str:
    s = c.success
    if s.rate is None or s.lo is None or s.hi is None:
        return "-"
    return f"{s.k}/{s.n} {100 * s.rate:.0f}% [{100 * s.lo:.0f}-{100 * s.hi:.0f}]"


def _cells(st: StudyStats) -> list[tuple[tuple, str]]:
    """``[(sweep, operator), ...]`` in display order: per sweep value the pooled cell first, then each operator."""
    seen: dict[tuple, None] = {}
    for c in st.conditions:
        seen.setdefault((c.sweep, c.operator), None)
    return sorted(seen, key=lambda k: ([c.sweep for c in st.conditions].index(k[0]), k[1] != "all",
                                       list(st.operators).index(k[1]) if k[1] in st.operators else -1))


def _mean_sd(s) -> str:
    return "-" if s.mean is None else f"{_g(s.mean)} ± {_g(s.sd, 2)} ({s.n})"


def _block_title(st: StudyStats, sweep: tuple, op: str) -> str:
    who = "all operators (pooled)" if op == "all" else f"operator {op}"
    where = f", {', '.join(f'{k} = {v}' for k, v in sweep)}" if sweep else ""
    return f"== {who}{where} =="


def _headline(st: StudyStats) -> list[str]:
    """One line per comparison of the pooled cells (or of the one operator): the key metrics whose
    Holm-adjusted p is below ``1 - confidence``, with the mean difference and its CI."""
    top = "all" if len(st.operators) > 1 else (st.operators[0] if st.operators else None)
    cmps = [c for c in st.comparisons if c.operator == top]
    if not cmps:
        return []
    alpha = 1 - st.confidence
    out = ["", f"Headline (key metrics with Holm p < {alpha:.2g}; {'all operators' if top == 'all' else top}):"]
    for c in cmps:
        where = "".join(f", {k.rsplit('.', 1)[-1]}={v}" for k, v in c.sweep)
        hits = [d for d in c.diffs if d.family == "key" and d.p_holm is not None and d.p_holm < alpha]
        found = "; ".join(f"{SHORT.get(d.metric, d.metric)} {_with_ci(d.mean, d.mean_lo, d.mean_hi)} "
                          f"(p Holm {_g(d.p_holm, 2)})" for d in hits)
        out.append(f"  {c.gains} - {c.baseline}{where} ({c.n_pairs} pairs): "
                   + (found if hits else "no key metric differs"))
    return out


def stats_text(st: StudyStats) -> str:
    """The terminal table: per (sweep value, operator) block, the key metrics per gain mode (mean ± sd (n))
    and their paired differences against the baseline."""
    keys = [m for m in st.metrics if m in SHORT]
    n_key = 1 + sum(family(m) == "key" for m in st.metrics)
    n_other = len(st.metrics) + 1 - n_key
    out = ["Study statistics"] + _header(st)
    out += ["Per gain mode: success k/n rate [CI], metrics mean ± sd (n defined). Paired: means over the n "
            f"pairs, d = gains - {st.baseline}, mean and median of d [CI]; p Wilcoxon signed-rank (success: exact "
            f"McNemar), Holm over the {n_key} key metrics (the other {n_other} form a second family); r_rb "
            "rank-biserial, d_z Cohen's."]
    out += _headline(st)
    for sweep, op in _cells(st):
        conds = [c for c in st.conditions if (c.sweep, c.operator) == (sweep, op)]
        rows = [["success"] + [_success_cell(c) for c in conds]]
        for m in keys:
            rows.append([SHORT[m]] + [_mean_sd(c.summary(m)) for c in conds])
        out += ["", _block_title(st, sweep, op)] + _table(["metric"] + [c.gains for c in conds], rows, 1)
        for cmp in st.comparisons:
            if (cmp.sweep, cmp.operator) != (sweep, op):
                continue
            rows = []
            for m in ["success"] + keys:
                d = cmp.diff(m)
                rows.append([SHORT[m], str(d.n), _g(d.base_mean), _g(d.other_mean),
                             _with_ci(d.mean, d.mean_lo, d.mean_hi), _with_ci(d.median, d.median_lo, d.median_hi),
                             _g(d.p, 3), _g(d.p_holm, 3), _g(d.rank_biserial, 2), _g(d.cohen_dz, 2)])
            out += [""] + _table([f"{cmp.gains} - {cmp.baseline} ({cmp.n_pairs} pairs)", "n", st.baseline, cmp.gains,
                                  "mean d [CI]", "median d [CI]", "p", "p Holm", "r_rb", "d_z"], rows, 1)
            if cmp.unpaired:
                out.append(f"unpaired ({cmp.gains} vs {st.baseline}): {len(cmp.unpaired)} trial(s) "
                           f"{', '.join(cmp.unpaired)}")
    return "\n".join(out)


def _md_table(head: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"] + \
        ["| " + " | ".join(r) + " |" for r in rows] + [""]


def _cmp_title(st: StudyStats, cmp: Comparison) -> str:
    sweep = f", {_sweep_text(cmp.sweep, st.sweep_keys)}" if cmp.sweep else ""
    return f"{cmp.gains} - {cmp.baseline}, operator {cmp.operator}{sweep} ({cmp.n_pairs} pairs)"


def stats_markdown(st: StudyStats) -> str:
    """Markdown: success rates, every metric per condition, every paired difference per comparison."""
    out = ["# Study statistics", ""] + [f"- {x}" for x in _header(st)] + [""]
    head = _headline(st)
    if head:
        out += ["## Headline", "", head[1], ""] + [f"- {x.strip()}" for x in head[2:]] + [""]
    pre = _prefix_head(st)
    out += ["## Success rate", ""]
    out += _md_table(pre + ["gains", "n", "successes", "rate", "CI"], [
        _cell_prefix(st, c.operator, c.sweep) + [c.gains, str(c.success.n), str(c.success.k), _g(c.success.rate),
                                                  _ci(c.success.lo, c.success.hi)] for c in st.conditions])
    out += ["## Metrics per condition", ""]
    for m in st.metrics:
        out += [f"### {label(m)}", ""]
        rows = []
        for c in st.conditions:
            s = c.summary(m)
            rows.append(_cell_prefix(st, c.operator, c.sweep) + [c.gains, str(s.n), str(s.n_missing), _g(s.mean),
                                                                  _g(s.sd), _g(s.median), _g(s.q25), _g(s.q75),
                                                                  _ci(s.mean_lo, s.mean_hi)])
        out += _md_table(pre + ["gains", "n", "undefined", "mean", "sd", "median", "q25", "q75", "mean CI"], rows)
    if st.comparisons:
        out += ["## Paired differences", "",
                f"d = x(gains) - x({st.baseline}) over pairs of equal operator, sweep values and seed. p: Wilcoxon "
                f"signed-rank on the non-zero differences (success: exact McNemar on the discordant pairs); "
                f"p Holm: Holm across the metrics of the comparison within the family (key: success and the key "
                f"metrics; other: the rest); r_rb: matched-pairs rank-biserial; "
                f"d_z: mean(d)/sd(d). +/-/0: pairs with d > 0, < 0, = 0.", ""]
        for cmp in st.comparisons:
            out += [f"### {_cmp_title(st, cmp)}", ""]
            if cmp.unpaired:
                out += [f"Unpaired trials (not in any pair): {', '.join(cmp.unpaired)}", ""]
            rows = [[label(d.metric), str(d.n), str(d.n_missing), _g(d.base_mean), _g(d.other_mean), _g(d.mean),
                     _ci(d.mean_lo, d.mean_hi), _g(d.median), _ci(d.median_lo, d.median_hi),
                     f"{d.n_pos}/{d.n_neg}/{d.n_zero}", d.test, _g(d.p, 3), d.family, _g(d.p_holm, 3),
                     _g(d.rank_biserial, 3), _g(d.cohen_dz, 3)] for d in cmp.diffs]
            out += _md_table(["metric", "n", "undefined", st.baseline, cmp.gains, "mean d", "CI", "median d", "CI",
                              "+/-/0", "test", "p", "family", "p Holm", "r_rb", "d_z"], rows)
    return "\n".join(out)
